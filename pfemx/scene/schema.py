"""Scene: the typed, validated content of a scene file (see ``docs/scenes.md``).

Units are the seed's: mm, s, N, MPa, K; density in N·s²/mm⁴. Nothing here imports
DOLFINx, so a bad scene fails in milliseconds, before any computation.

The scene declares its physics by its sections: ``[material]`` and ``[formulation]`` give
the mechanics; later effects (``[thermal]``, ``[plasticity]``, ``[dynamics]``,
``[contact]``, ``[remesh]``) enter the same way and the driver builds only those present.

Each section's keys and defaults are written once, on the fields of its dataclass (``None``:
not given, the run derives the value); the readers take them from ``dataclasses.fields``.
``[plasticity]`` is read from the hardening registry (:mod:`pfemx.materials.hardening`), and
tables without physics (``[study]``) from the parsers other modules register (SECTIONS).
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import itertools
import math
import os
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..materials.hardening import LAWS, THETA_REF
from .errors import SceneError, locate_key
from .expressions import ScalarFunction, first_nonfinite, parse_scalar_function

__all__ = [
    "SECTIONS", "BoundaryCondition", "Formulation", "Geometry", "Material", "Output", "Region", "Remesh", "Scene",
    "SizeEstimate", "Solver", "TimeStepping", "Tool", "Wall", "estimate_size", "physical_memory", "register_section",
    "scene_from_dict",
]

#: sections a later version fills in; a scene naming one gets a clear error, not silence
PLANNED_SECTIONS: dict[str, str] = {}
#: the sections this module reads; SECTIONS adds those registered by other modules
TOP_KEYS = {"title", "geometry", "regions", "material", "formulation", "bc", "time", "solver", "output",
            "plasticity", "thermal", "dynamics", "contact", "remesh"}
#: extra top-level tables without physics: name → ``parse(table, fail=...)``, whose value is
#: ``Scene.sections[name]``. pfemx.study registers ``[study]``; the schema imports none of them.
SECTIONS: dict[str, Callable] = {}


def register_section(name: str, parse: Callable) -> None:
    """Let scenes hold the top-level table ``[name]``, read by ``parse(table, fail=fail)``;
    ``fail(key, message)`` raises the :class:`SceneError` with the file and line of the key."""
    if name in TOP_KEYS:
        raise ValueError(f"[{name}] is a section of the scene schema itself")
    SECTIONS[name] = parse

AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class Geometry:
    """Initial body. ``type``: box | mapped_box | cylinder | gmsh. Lengths in mm.

    ``dimension`` 2: a plane body meshed with triangles in the x–y plane (box or gmsh; ``lower``,
    ``upper`` and ``divisions`` have 2 entries), under the hypothesis ``formulation.plane``.
    """

    type: str
    dimension: int = 3
    lower: tuple[float, float, float] = (0.0, 0.0, 0.0)
    upper: tuple[float, float, float] = (1.0, 1.0, 1.0)
    divisions: tuple[int, int, int] = (1, 1, 1)
    corners: tuple[tuple[float, float, float], ...] | None = None
    radius: float = 0.0
    length: float = 0.0
    axis: str = "z"
    size: float = 0.0
    sector: float = 360.0
    file: str | None = None
    transform: tuple[ScalarFunction, ScalarFunction, ScalarFunction] | None = None


#: the geometric selectors of a region (exactly one, or none when filters/combinations say it all)
REGION_SELECTORS = ("plane", "box", "cylinder", "sphere", "physical", "point", "all")
#: the keys that narrow or combine a region: an outward-normal filter and references to other regions
REGION_FILTERS = ("normal", "all_of", "any_of", "none_of")


@dataclass(frozen=True)
class Region:
    """A named set of boundary facets/particles (lengths in mm, angles in degrees).

    ``kind`` is the geometric selector (one of REGION_SELECTORS), ``"normal"`` for a region given
    by its outward-normal filter alone, or ``"combination"`` for one given by ``all_of``/``any_of``/
    ``none_of`` alone. The selected facets are then narrowed: by ``normal`` (boundary facets whose
    outward unit normal lies within ``angle`` of it), intersected with every region of ``all_of``,
    with the union of ``any_of``, and those of any region of ``none_of`` removed.
    """

    name: str
    kind: str
    axis: str | None = None
    value: float | None = None
    lower: tuple[float, float, float] | None = None
    upper: tuple[float, float, float] | None = None
    physical: str | int | None = None
    point: tuple[float, float, float] | None = None
    centre: tuple[float, float, float] | None = None
    radius: float | None = None
    normal: tuple[float, float, float] | None = None  # unit vector
    angle: float = 10.0
    all_of: tuple[str, ...] = ()
    any_of: tuple[str, ...] = ()
    none_of: tuple[str, ...] = ()
    tol: float = 1e-8

    @property
    def references(self) -> tuple[str, ...]:
        """The other regions this one is combined with."""
        return self.all_of + self.any_of + self.none_of


@dataclass(frozen=True)
class Material:
    """Elastic law. ``neo_hookean``: uncoupled U(J) = κ/2 (½(J²−1) − ln J), W = μ/2 (tr b̄ − 3)
    (seed eq. 30); ``linear_elastic``: Hooke. E, μ, κ in MPa, density in N·s²/mm⁴."""

    law: str
    E: float
    nu: float
    density: float | None = None

    @property
    def mu(self) -> float:
        """Shear modulus μ = E / (2(1+ν)) [MPa]."""
        return self.E / (2.0 * (1.0 + self.nu))

    @property
    def kappa(self) -> float:
        """Bulk modulus κ = E / (3(1−2ν)) [MPa]."""
        return self.E / (3.0 * (1.0 - 2.0 * self.nu))

    @property
    def lmbda(self) -> float:
        """Lamé λ = κ − 2μ/3 [MPa]."""
        return self.kappa - 2.0 * self.mu / 3.0


@dataclass(frozen=True)
class Formulation:
    """``type``: u | u-p | u-phi (seed eqs. 1–4, 11–23); ``kinematics``: finite | linear;
    ``stabilization``: αs of the PPP term (seed eq. 10); ``plane`` (2D bodies only): strain |
    axisymmetric, the out-of-plane kinematics (F₃₃ = 1, or r/R about the axis x = 0)."""

    type: str = "u-p"
    kinematics: str = "finite"
    stabilization: float = 1.0
    plane: str | None = None


@dataclass(frozen=True)
class Plasticity:
    """J2 plasticity (seed eqs. 33–35): ``hardening`` law name and its parameters (MPa, 1/K, K, 1/s)."""

    hardening: str
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ThermalBC:
    """``temperature`` [K] or outward ``flux`` q̄ = −k∇θ·n [N/(mm·s) = mW/mm²] on a region."""

    region: str
    type: str
    value: ScalarFunction


@dataclass(frozen=True)
class Thermal:
    """Heat equation (seed eqs. 6, 24–29) coupled by the isothermal split.

    conductivity k [N/(s·K)], capacity c [mm²/(s²·K)], expansion α [1/K], Taylor–Quinney χ [-],
    temperatures in K. Density comes from ``material.density``.
    """

    conductivity: float
    capacity: float
    expansion: float = 0.0
    taylor_quinney: float = 0.9
    initial_temperature: float = THETA_REF
    reference_temperature: float | None = None  # None: initial_temperature (a read scene always has a number)
    bcs: tuple[ThermalBC, ...] = ()
    lumped_capacity: bool = False  # vertex-rule (lumped) ρc θ̇ and source: no over/undershoot
    # volume change of the thermoelastic source −3ακθ Δln J: "element" (det F of each element) or
    # "mixed" (the formulation's own volumetric field: p/κ + 3α(θ − θ_ref) for u–p, ln φ for u–φ)
    thermoelastic_volume: str = "element"


@dataclass(frozen=True)
class Dynamics:
    """Implicit Newmark-β (β, γ; default average acceleration); initial velocity [mm/s] per axis."""

    beta: float = 0.25
    gamma: float = 0.5
    initial_velocity: tuple[ScalarFunction, ScalarFunction, ScalarFunction] | None = None


@dataclass(frozen=True)
class Wall:
    """Rigid frictionless plane: the body stays on the side n·(x − point) ≥ 0 (2D bodies: a line
    of the plane, or of the meridian section in axisymmetry — a plane z = c, a cylinder r = c or a
    cone of the revolved body; ``point`` and ``normal`` have the body's 2 or 3 components); penalty κ [N/mm³]
    (``None``: ``penalty_factor`` × E / h_min of the initial mesh); ``augmented``: carry a contact
    multiplier per particle from step to step (augmented Lagrangian, :mod:`pfemx.effects.contact`),
    updated within the step until no particle penetrates deeper than ``max_penetration`` [mm]
    (``None``: once per step)."""

    name: str
    point: tuple[float, ...]
    normal: tuple[float, ...]
    penalty: float | None = None
    penalty_factor: float = 1000.0
    region: str | None = None
    augmented: bool = False
    max_penetration: float | None = None


@dataclass(frozen=True)
class Tool:
    """Rigid parametric cutting tool (seed §3, Fig. 3): rake and flank planes joined by a tip
    cylinder of radius R [mm]; angles in degrees; the tip centre moves as ``tip`` + ``velocity``·t
    [mm, mm/s]. See :class:`pfemx.tools.CuttingTool` for the frame. Penalty κ [N/mm³] (``None``:
    ``penalty_factor`` × E / h_min of the initial mesh, as for walls). Coulomb ``friction`` μ
    (0: frictionless), ``tangential_penalty`` ε_T [N/mm³] (``None``: the normal κ), the
    fraction ``heat_partition`` of the frictional power that heats the workpiece and
    ``augmented``: carry a contact multiplier per particle from step to step (augmented
    Lagrangian, :mod:`pfemx.effects.tools`), updated within the step until no particle penetrates
    deeper than ``max_penetration`` [mm] (``None``: once per step). ``active_set``: which particles
    the penalty acts on during a Newton solve, "iterate" (those with g ≤ 0 at every iterate) or
    "frozen" (a set fixed for the solve, checked after it and solved again when a particle of it
    is in tension beyond ``active_set_tolerance`` times the peak contact pressure or one outside
    it penetrates deeper than that fraction of the deepest particle) or "grow" (frozen, but a
    particle joins it at the iterate it reaches the tool)."""

    name: str
    radius: float
    rake_angle: float
    flank_angle: float
    tip: tuple[float, float, float]
    cutting_direction: tuple[float, float, float]
    feed_direction: tuple[float, float, float]
    width: float | None = None
    inclination: float = 0.0
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    penalty: float | None = None
    penalty_factor: float = 1000.0
    region: str | None = None
    friction: float = 0.0
    tangential_penalty: float | None = None
    heat_partition: float = 1.0
    augmented: bool = False
    max_penetration: float | None = None
    active_set: str = "iterate"
    active_set_tolerance: float = 0.01

    def tip_at(self, t: float) -> tuple[float, float, float]:
        """Centre of the tip circle at time t [s]: tip + velocity·t [mm]."""
        return tuple(c + v * t for c, v in zip(self.tip, self.velocity, strict=True))


@dataclass(frozen=True)
class Remesh:
    """PFEM domain regeneration (seed Box 1) every ``every`` steps; lengths in mm.

    ``h_max``: split the longest edge of elements longer than this (None: ``h_factor`` × the
    initial mean edge length); ``plastic_work``: also split elements whose plastic work of the
    last step per unit volume exceeds this [MPa] (None: off), unless their longest edge is
    below ``h_min`` (None: ½ × the initial mean edge; a density criterion alone never stops,
    since a split element keeps the density); ``remove_fraction``: remove interior
    particles closer than this fraction of the local size; ``smooth_threshold``: Laplacian
    smoothing where ēᵖ ≥ this; ``min_quality``: radius-ratio bound for slivers;
    ``reconnect``: re-tessellate even when no particle was added, removed or moved;
    ``refine_boundary``: also split long boundary edges at Hermite-corrected midpoints (curved
    surfaces stay curved; symmetry planes and sharp edges stay exact); ``alpha``: detect the
    boundary by the α-shape (R_e < α h) so it follows separation and folding (None: keep it);
    ``transfer``: the Gauss-point history rule, "closest" | "sampled" | "nodal"
    (:mod:`pfemx.remesh.transfer`).

    The size field (:mod:`pfemx.remesh.sizing`, off unless ``size_edge`` or ``size_zone`` is
    given): h = clip(min(``size_edge`` + ``size_slope`` × ⟨d − ``size_band``⟩, ``size_zone`` where
    the last step's plastic work per unit volume exceeds ``size_work`` [MPa], ``size_far``), lower,
    far) [mm], d the distance to the tools' cutting edges [mm] (``size_band`` [mm]: the band
    around the edge where h stays ``size_edge``), graded so that neighbouring sizes differ by at
    most ``size_grading`` (h_i ≤ h_j + (γ − 1)|x_i − x_j|); ``size_far`` None: the h_max above;
    ``size_profile``: lengths in the tool's profile plane (a plane-strain slab refines in its
    plane only). ``zz_field``: "ep" | "stress" (None: off), remove interior particles whose
    patch's mean Zienkiewicz–Zhu error is below ``zz_tolerance`` (:mod:`pfemx.remesh.estimator`).
    ``coarsen``: a fraction in (0, 1] (None: off), remove the interior particles (of a 2D body
    also those on a flat stretch of its boundary, of a 3D body with ``alpha`` those on a flat
    stretch of its surface) whose mean edge is below it × the size field,
    where the hole of their removal stays about within the field
    (:func:`pfemx.remesh.particles.coarsen_removals`).
    """

    every: int = 1
    h_max: float | None = None
    h_factor: float = 1.5
    plastic_work: float | None = None
    remove_fraction: float = 0.3
    smooth_threshold: float = 0.5
    min_quality: float = 0.05
    reconnect: bool = True
    refine_boundary: bool = False
    alpha: float | None = None
    transfer: str = "sampled"
    h_min: float | None = None
    size_edge: float | None = None
    size_far: float | None = None
    size_slope: float = 0.5
    size_grading: float = 1.5
    size_zone: float | None = None
    size_work: float | None = None
    size_profile: bool = False
    size_band: float = 0.0
    zz_field: str | None = None
    zz_tolerance: float = 0.02
    coarsen: float | None = None


@dataclass(frozen=True)
class BoundaryCondition:
    """One condition on one region. ``type``: displacement | velocity | symmetry | traction | pressure.

    ``components`` maps axis index → function of (t, X) for displacement [mm] / velocity [mm/s];
    ``vector`` is a traction [MPa] per axis; ``scalar`` a follower pressure [MPa]. ``area``: the
    area a traction is given per, "current" (the deformed surface: the force grows as it stretches)
    or "reference" (the surface at t = 0: a dead load, total force fixed).
    """

    region: str
    type: str
    components: dict[int, ScalarFunction] = field(default_factory=dict)
    vector: tuple[ScalarFunction, ScalarFunction, ScalarFunction] | None = None
    scalar: ScalarFunction | None = None
    normal: int | None = None
    area: str = "current"


@dataclass(frozen=True)
class TimeStepping:
    """Pseudo-time or time [s]: ``end``, first ``dt``, bounds and cutback control.

    A converged step is also judged by its size in the solution: it is cut back when an element's
    equivalent plastic strain grows by more than ``max_plastic_increment`` [-] or its step
    deformation gradient f = I + ∇Δu departs from I by more than ``max_strain_increment`` [-]
    (‖f − I‖₂, the largest stretch or rotation of the step); None: no bound.

    A run that stops after its cutbacks has reached a limit load (status "limit reached") when the
    current stiffness parameter of its last converged step along the surface loads' path is below
    ``limit_stiffness`` [-] (:mod:`pfemx.solver.limit`); 0 turns the detection off.

    ``control``: "load" — each step prescribes the loads of its end time; "arc_length" — the
    load factor λ = (t − start)/(end − start) is an unknown of each step, found with the
    displacement increment on a cylindrical arc ‖Δu‖ = Δs (Crisfield), so the run follows the
    response to a limit load and ends there, "limit reached" (:mod:`pfemx.solver.arclength`).
    """

    end: float
    dt: float
    dt_min: float
    dt_max: float
    max_cutbacks: int = 6
    growth: float = 1.5
    easy_iterations: int = 5
    start: float = 0.0
    max_plastic_increment: float | None = None
    max_strain_increment: float | None = None
    limit_stiffness: float = 0.01
    control: str = "load"


@dataclass(frozen=True)
class Solver:
    """SNES Newton with line search; ``linear``: mumps | gamg | fieldsplit (u–p only: FGMRES + Schur
    field split with GAMG, ``pfemx.solver.snes.FIELDSPLIT``) | custom (then ``petsc`` holds all)."""

    rtol: float = 1e-8
    atol: float = 1e-8
    stol: float = 0.0
    max_it: int = 25
    linesearch: str = "basic"  # full Newton steps; see docs/scenes.md on "bt"
    linesearch_order: int | None = None  # bt/cp: 1 halving, 2 quadratic, 3 cubic fit (None: PETSc's 3)
    linear: str = "mumps"
    predictor: str = "previous"
    petsc: dict = field(default_factory=dict)
    max_step: float | None = None  # mm: largest particle move per Newton update (None: no limit)
    penalty_continuation: tuple = ()  # factors < 1 on the contact penalties for a failed step's retry
    reuse_factorization: float = 0.0  # mumps: keep the LU where ‖R‖ fell below this fraction of the last (0: never)
    lu_precision: str = "double"  # mumps: "single" factors in single precision, GMRES refines in double
    stall_iterations: int = 0  # give a solve up when ‖R‖ fell by less than stall_reduction over these (0: never)
    stall_reduction: float = 0.5  # the factor ‖R‖ must fall by over stall_iterations iterations


@dataclass(frozen=True)
class Output:
    """What is written: fields every ``interval`` steps (0: last only), probes, reactions, and a
    checkpoint every ``checkpoint`` steps (0: only at the end of the run, also a failed one)."""

    interval: int = 1
    fields: bool = True
    probes: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    reactions: tuple[str, ...] = ()
    checkpoint: int = 0


@dataclass(frozen=True)
class Scene:
    """A validated scene. Build with :func:`pfemx.load_scene` or :func:`scene_from_dict`."""

    title: str
    geometry: Geometry
    regions: dict[str, Region]
    material: Material
    formulation: Formulation
    bcs: tuple[BoundaryCondition, ...]
    time: TimeStepping
    solver: Solver
    output: Output
    plasticity: Plasticity | None = None
    thermal: Thermal | None = None
    dynamics: Dynamics | None = None
    walls: tuple[Wall, ...] = ()
    remesh: Remesh | None = None
    tools: tuple[Tool, ...] = ()
    sections: dict = field(default_factory=dict)  # registered sections (SECTIONS), ignored by the solver
    raw: dict = field(compare=False, repr=False, default_factory=dict)
    source: str | None = field(compare=False, default=None)
    base_dir: str = field(compare=False, default=".")

    @property
    def study(self):
        """The ``[study]`` section (a :class:`pfemx.study.StudySpec`, read by ``pfemx study``) or ``None``."""
        return self.sections.get("study")

    @property
    def effects(self) -> tuple[str, ...]:
        """Names of the physical effects this scene declares (what the driver builds)."""
        eff = ["mechanics"]
        if self.plasticity is not None:
            eff.append("plasticity")
        if self.thermal is not None:
            eff.append("thermal")
        if self.dynamics is not None:
            eff.append("dynamics")
        if self.walls or self.tools:
            eff.append("contact")
        if any(bc.type in ("traction", "pressure") for bc in self.bcs):
            eff.append("surface_loads")
        if self.remesh is not None:
            eff.append("remesh")
        return tuple(eff)

    @property
    def estimate(self) -> SizeEstimate | None:
        """Pre-flight size of the initial mesh and memory need (``None`` for a gmsh file)."""
        return estimate_size(self.geometry, self.formulation, self.solver.linear)

    def replace(self, **changes) -> Scene:
        """A new validated scene with dotted keys changed, e.g. ``replace(**{"material.E": 70})``.

        Entries of ``[[bc]]`` are addressed by index: ``replace(**{"bc.1.ux": "0.5*t"})``.
        """
        raw = copy.deepcopy(self.raw)
        for dotted, value in changes.items():
            node = raw
            parts = dotted.split(".")
            for i, p in enumerate(parts):
                last = i == len(parts) - 1
                if isinstance(node, list):  # "bc.1.ux": an entry of an array of tables
                    if not p.isdigit() or int(p) >= len(node):
                        raise SceneError(dotted, f"'{p}' is not an index of the {len(node)} entries there")
                    p = int(p)
                    if last:
                        node[p] = value
                    else:
                        node = node[p]
                elif not isinstance(node, dict):
                    raise SceneError(dotted, f"'{'.'.join(parts[:i])}' holds a value, not a table with key '{p}'")
                elif last:
                    node[p] = value
                else:
                    node = node.setdefault(p, {})
        return scene_from_dict(raw, source=self.source, base_dir=self.base_dir)


# ----------------------------------------------------------------------------------------
class _Reader:
    """Checks values and raises SceneError with the dotted key, source file and line."""

    def __init__(self, text: str | None, source: str | None):
        self.text, self.source = text, source
        #: (key, function, role) of every function read; sampled once the scene is read (_check_functions)
        self.functions: list[tuple[str, ScalarFunction, str]] = []

    def fail(self, key: str, message: str):
        raise SceneError(key, message, source=self.source, line=locate_key(self.text, key))

    def table(self, d: dict, key: str, allowed: set[str], required: set[str] = frozenset()) -> dict:
        if not isinstance(d, dict):
            self.fail(key, f"expected a table, got {type(d).__name__}")
        for k in d:
            if k not in allowed:
                self.fail(f"{key}.{k}" if key else k, f"unknown key; expected one of {sorted(allowed)}")
        for k in required:
            if k not in d:
                self.fail(f"{key}.{k}" if key else k, "is required but missing")
        return d

    def number(self, d: dict, key: str, name: str, default=MISSING, *, positive=False, nonneg=False,
               integer=False):
        """``d[name]`` as a float (int if ``integer``); ``default`` when absent (``MISSING``: required)."""
        full = f"{key}.{name}"
        if name not in d:
            if default is MISSING:
                self.fail(full, "is required but missing")
            return default
        v = d[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(full, f"expected a {'whole ' if integer else ''}number, got {type(v).__name__} {v!r}")
        if not _finite(v):
            self.fail(full, f"expected a finite number, got {_show(v)}")
        if integer and not float(v).is_integer():
            self.fail(full, f"expected a whole number, got {v!r}")
        if positive and v <= 0:
            self.fail(full, f"must be > 0, got {v!r}")
        if nonneg and v < 0:
            self.fail(full, f"must be >= 0, got {v!r}")
        return int(v) if integer else float(v)

    def choice(self, d: dict, key: str, name: str, options: tuple[str, ...], default=MISSING) -> str:
        full = f"{key}.{name}"
        if name not in d:
            if default is MISSING:
                self.fail(full, f"is required but missing; expected one of {list(options)}")
            return default
        v = d[name]
        if not isinstance(v, str) or v not in options:
            self.fail(full, f"expected one of {list(options)}, got {v!r}")
        return v

    def flag(self, d: dict, key: str, name: str, default: bool) -> bool:
        """``d[name]`` as ``true`` / ``false``; ``default`` when absent."""
        v = d.get(name, default)
        if not isinstance(v, bool):
            self.fail(f"{key}.{name}", f"expected true or false, got {v!r}")
        return v

    def vector(self, v, full: str, n: int = 3, *, integer=False, positive=False) -> tuple:
        if not isinstance(v, list) or len(v) != n:
            self.fail(full, f"expected a list of {n} numbers, got {v!r}")
        for a in v:
            if isinstance(a, bool) or not isinstance(a, (int, float)) or not _finite(a):
                self.fail(full, f"expected a list of {n} numbers, got {_show(v)}")
            if integer and not float(a).is_integer():
                self.fail(full, f"expected whole numbers, got {v!r}")
            if positive and a <= 0:
                self.fail(full, f"entries must be > 0, got {v!r}")
        return tuple(int(a) for a in v) if integer else tuple(float(a) for a in v)

    def function(self, v, full: str, *, allow_space: bool, role: str = "run") -> ScalarFunction:
        """A function of the scene; ``role`` says where it is sampled at load (see _check_functions):
        "run" over [time.start, time.end] (on the initial body's points if it uses x, y, z),
        "transform" at t = 0 on the generated mesh's points, "initial" at t = 0 on the initial body's."""
        try:
            fn = parse_scalar_function(v, allow_space=allow_space, key=full)
        except ValueError as err:
            self.fail(full, str(err))
        self.functions.append((full, fn, role))
        return fn


def _finite(v: float) -> bool:
    """A finite number that fits a float (TOML integers have no size limit)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _show(v) -> str:
    """A value for a message: an integer beyond the float range by its number of digits."""
    if isinstance(v, list):
        return "[" + ", ".join(_show(a) for a in v) + "]"
    if isinstance(v, int) and not isinstance(v, bool) and not _finite(v):
        return f"an integer of {len(str(abs(v)))} digits"
    return repr(v)


def _keys(cls, **renamed: str) -> set[str]:
    """The scene keys of a section: the fields of its dataclass (``renamed``: field → scene key)."""
    return {renamed.get(f.name, f.name) for f in dataclasses.fields(cls)}


def _defaults(cls) -> SimpleNamespace:
    """The defaults of a section, by field name: the dataclass's own (MISSING where it has none)."""
    return SimpleNamespace(**{f.name: f.default if f.default_factory is MISSING else f.default_factory()
                              for f in dataclasses.fields(cls)})


def _geometry(r: _Reader, d: dict) -> Geometry:
    key = "geometry"
    kind = r.choice(r.table(d, key, _keys(Geometry), {"type"}), key, "type", ("box", "mapped_box", "cylinder", "gmsh"))
    dim = r.number(d, key, "dimension", _defaults(Geometry).dimension, integer=True)
    if dim not in (2, 3):
        r.fail(f"{key}.dimension", f"expected 2 (a plane body of triangles) or 3, got {dim}")
    if dim == 2 and kind not in ("box", "gmsh"):
        r.fail(f"{key}.type", f"a 2D body (geometry.dimension = 2) is a 'box' or a 'gmsh' file, not {kind!r}")
    g = _geometry_kind(r, d, key, kind, dim)
    if "transform" in d:
        t = d["transform"]
        names = "[x', y', z'] in x, y, z" if dim == 3 else "[x', y'] in x, y"
        if not isinstance(t, list) or len(t) != dim:
            r.fail(f"{key}.transform", f"expected {dim} formulas {names}, got {t!r}")
        fns = tuple(r.function(c, f"{key}.transform", allow_space=True, role="transform") for c in t)
        g = Geometry(**{**g.__dict__, "transform": fns})
    return g


def _geometry_kind(r: _Reader, d: dict, key: str, kind: str, dim: int = 3) -> Geometry:
    if kind in ("box", "mapped_box"):
        divisions = r.vector(d.get("divisions"), f"{key}.divisions", dim, integer=True, positive=True)
        if kind == "box":
            lower = r.vector(d.get("lower"), f"{key}.lower", dim)
            upper = r.vector(d.get("upper"), f"{key}.upper", dim)
            if any(u <= lo for lo, u in zip(lower, upper, strict=True)):
                r.fail(f"{key}.upper", f"must exceed 'lower' in every axis, got lower={lower} upper={upper}")
            return Geometry(kind, dim, lower=lower, upper=upper, divisions=divisions)
        c = d.get("corners")
        if not isinstance(c, list) or len(c) != 8:
            r.fail(f"{key}.corners", "expected 8 corner points [[x,y,z], ...] ordered like a unit cube's "
                   "(x fastest, then y, then z)")
        corners = tuple(r.vector(p, f"{key}.corners") for p in c)
        _check_hexahedron(r, f"{key}.corners", np.array(corners))
        return Geometry(kind, divisions=divisions, corners=corners)
    D = _defaults(Geometry)
    if kind == "cylinder":
        sector = r.number(d, key, "sector", D.sector, positive=True)
        if sector > 360.0:
            r.fail(f"{key}.sector", f"the angle of the cylinder sector is at most 360 degrees, got {sector}")
        return Geometry(kind, radius=r.number(d, key, "radius", positive=True),
                        length=r.number(d, key, "length", positive=True),
                        axis=r.choice(d, key, "axis", tuple(AXES), D.axis),
                        size=r.number(d, key, "size", positive=True), sector=sector)
    f = d.get("file")
    if not isinstance(f, str) or not f.endswith((".geo", ".msh")):
        r.fail(f"{key}.file", f"expected a path to a .geo or .msh file, got {f!r}")
    size = r.number(d, key, "size", D.size, nonneg=True)
    return Geometry(kind, dim, file=f, size=size)


def _check_hexahedron(r: _Reader, key: str, corners: np.ndarray) -> None:
    """Refuse a flat or folded ``mapped_box``: the trilinear map's Jacobian at the 8 corners must
    be non-zero and of one sign (a consistently mirrored ordering is a valid body)."""
    dets = []
    for k in range(8):
        a, b, c = k & 1, (k >> 1) & 1, (k >> 2) & 1
        # the three edges of the unit cube leaving corner k, mapped: dX/ds, dX/dt, dX/du there
        edges = [corners[1 + 2 * b + 4 * c] - corners[2 * b + 4 * c], corners[a + 2 + 4 * c] - corners[a + 4 * c],
                 corners[a + 2 * b + 4] - corners[a + 2 * b]]
        dets.append(float(np.linalg.det(np.array(edges))))
    scale = float(np.ptp(corners, axis=0).max()) ** 3
    worst = int(np.argmin(np.abs(dets)))
    if scale == 0.0 or abs(dets[worst]) <= 1e-12 * scale:
        r.fail(key, f"the hexahedron is flat at corner {worst} (its three edges there span no volume): "
               "the 8 corners must enclose a volume")
    if min(dets) < 0.0 < max(dets):
        k = int(np.argmin(dets) if sum(d > 0 for d in dets) > 4 else np.argmax(dets))
        r.fail(key, f"the hexahedron is folded at corner {k} (the trilinear map turns inside out there): "
               "order the corners like a unit cube's, x fastest, then y, then z")


def _position(r: _Reader, v, full: str, dim: int) -> tuple[float, float, float]:
    """A point or direction of ``dim`` entries as its 3 coordinates (a 2D body lies in z = 0) [mm]."""
    return r.vector(v, full, dim) + (0.0,) * (3 - dim)


def _axes(dim: int) -> tuple[str, ...]:
    """The axis names of a body of dimension ``dim``: x, y (2D) or x, y, z."""
    return tuple(AXES)[:dim]


def _region(r: _Reader, name: str, d: dict, geometry: Geometry) -> Region:
    key = f"regions.{name}"
    r.table(d, key, {*REGION_SELECTORS, *REGION_FILTERS, "tol"})
    kinds = [k for k in REGION_SELECTORS if k in d]
    filters = [k for k in REGION_FILTERS if k in d]
    if len(kinds) > 1 or not (kinds or filters):
        r.fail(key, f"give exactly one selector of {', '.join(REGION_SELECTORS)}; got {kinds or 'none'}"
               + ("" if kinds else f" (or only the filters {', '.join(REGION_FILTERS)})"))
    if kinds == ["point"] and filters:
        r.fail(f"{key}.{filters[0]}", "a point region selects particles, not facets: it takes no filter")
    D = _defaults(Region)
    tol = r.number(d, key, "tol", D.tol, positive=True)
    base = _region_selector(r, name, key, kinds[0], d[kinds[0]], geometry, tol) if kinds else \
        Region(name, "normal" if "normal" in filters else "combination", tol=tol)
    extra = {}
    if "normal" in d:
        v = r.table(d["normal"], f"{key}.normal", {"direction", "angle"}, {"direction"})
        direction = np.array(_position(r, v["direction"], f"{key}.normal.direction", geometry.dimension))
        length = float(np.linalg.norm(direction))
        if length < 1e-12:
            r.fail(f"{key}.normal.direction", "must not be the zero vector")
        angle = r.number(v, f"{key}.normal", "angle", D.angle, nonneg=True)
        if angle >= 180.0:
            r.fail(f"{key}.normal.angle", f"an angle between directions is below 180 degrees, got {angle}")
        extra.update(normal=tuple(float(c) for c in direction / length), angle=angle)
    for k in ("all_of", "any_of", "none_of"):
        if k in d:
            v = d[k]
            if not isinstance(v, list) or not v or not all(isinstance(n, str) for n in v):
                r.fail(f"{key}.{k}", f"expected a non-empty list of region names, got {v!r}")
            extra[k] = tuple(v)
    return dataclasses.replace(base, **extra)


def _region_selector(r: _Reader, name: str, key: str, kind: str, v, geometry: Geometry, tol: float) -> Region:
    """The region of a geometric selector ``kind`` with the table or value ``v`` (points of a 2D body:
    2 entries; its plane selectors are lines x = value or y = value, its sphere a circle)."""
    dim = geometry.dimension
    if kind == "plane":
        r.table(v, f"{key}.plane", {"axis", "value"}, {"axis", "value"})
        axis = r.choice(v, f"{key}.plane", "axis", _axes(dim))
        return Region(name, kind, axis=axis, value=r.number(v, f"{key}.plane", "value"), tol=tol)
    if kind == "box":
        r.table(v, f"{key}.box", {"lower", "upper"}, {"lower", "upper"})
        return Region(name, kind, lower=_position(r, v["lower"], f"{key}.box.lower", dim),
                      upper=_position(r, v["upper"], f"{key}.box.upper", dim), tol=tol)
    if kind == "cylinder":
        k = f"{key}.cylinder"
        if dim == 2:
            r.fail(k, "a 2D body (geometry.dimension = 2) has no cylinder selector: use 'sphere' (a circle)")
        r.table(v, k, {"axis", "point", "radius"}, {"axis", "point", "radius"})
        return Region(name, kind, axis=r.choice(v, k, "axis", tuple(AXES)), point=r.vector(v["point"], f"{k}.point"),
                      radius=r.number(v, k, "radius", positive=True), tol=tol)
    if kind == "sphere":
        k = f"{key}.sphere"
        if isinstance(v, dict) and "center" in v:
            r.fail(f"{k}.center", "write 'centre' (the scene keys use British spelling)")
        r.table(v, k, {"centre", "radius"}, {"centre", "radius"})
        return Region(name, kind, centre=_position(r, v["centre"], f"{k}.centre", dim),
                      radius=r.number(v, k, "radius", positive=True), tol=tol)
    if kind == "physical":
        if geometry.type != "gmsh":
            r.fail(f"{key}.physical", f"a physical group needs geometry.type = 'gmsh', not '{geometry.type}'")
        if isinstance(v, bool) or not isinstance(v, (str, int)):
            r.fail(f"{key}.physical", f"expected a physical group name or tag, got {v!r}")
        return Region(name, kind, physical=v, tol=tol)
    if kind == "point":
        return Region(name, kind, point=_position(r, v, f"{key}.point", dim), tol=tol)
    if v is not True:
        r.fail(f"{key}.all", f"expected true, got {v!r}")
    return Region(name, kind, tol=tol)


def _check_combinations(r: _Reader, regions: dict[str, Region]) -> None:
    """Refuse a combination naming an unknown region, a point region, or itself (directly or
    through others): each is reported on the key of the list that names it."""
    for name, reg in regions.items():
        for k in ("all_of", "any_of", "none_of"):
            for other in getattr(reg, k):
                if other not in regions:
                    r.fail(f"regions.{name}.{k}", f"unknown region {other!r}; defined regions: {sorted(regions)}")
                if regions[other].kind == "point":
                    r.fail(f"regions.{name}.{k}", f"region '{other}' is a point (particles, not facets): "
                           "it cannot be combined")
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(path: list[str]) -> None:
        name = path[-1]
        state[name] = 1
        for k in ("all_of", "any_of", "none_of"):
            for other in getattr(regions[name], k):
                if state.get(other) == 1:
                    cycle = " -> ".join(path[path.index(other):] + [other])
                    r.fail(f"regions.{name}.{k}", f"region '{other}' refers back to '{name}' ({cycle}): "
                           "combinations must not form a cycle")
                if other not in state:
                    visit(path + [other])
        state[name] = 2

    for name in regions:
        if name not in state:
            visit([name])


def _material(r: _Reader, d: dict) -> Material:
    key = "material"
    r.table(d, key, _keys(Material), {"law", "E", "nu"})
    law = r.choice(d, key, "law", ("neo_hookean", "linear_elastic"))
    E = r.number(d, key, "E", positive=True)
    nu = r.number(d, key, "nu")
    if not -1.0 < nu < 0.5:
        r.fail(f"{key}.nu", f"Poisson's ratio must lie in (-1, 0.5) for the compressible law "
               f"'{law}' (use a mixed formulation with nu close to 0.5 for near-incompressibility), got {nu}")
    density = r.number(d, key, "density", _defaults(Material).density)
    if density is not None and density <= 0:
        r.fail(f"{key}.density", f"must be > 0 [N s^2/mm^4], got {density}")
    return Material(law, E, nu, density)


def _formulation(r: _Reader, d: dict, material: Material, dim: int = 3) -> Formulation:
    key = "formulation"
    r.table(d, key, _keys(Formulation), {"type"})
    D = _defaults(Formulation)
    kind = r.choice(d, key, "type", ("u", "u-p", "u-phi"))  # required: the dataclass default is for Python use
    kin = r.choice(d, key, "kinematics", ("finite", "linear"), D.kinematics)
    if kin == "finite" and material.law == "linear_elastic":
        r.fail(f"{key}.kinematics", "the law 'linear_elastic' is the small-strain limit: "
               "use kinematics = 'linear', or material.law = 'neo_hookean' for finite strain")
    alpha = r.number(d, key, "stabilization", D.stabilization, nonneg=True)
    if dim == 3 and "plane" in d:
        r.fail(f"{key}.plane", "only a 2D body (geometry.dimension = 2) has a plane hypothesis")
    plane = r.choice(d, key, "plane", ("strain", "axisymmetric"), "strain") if dim == 2 else D.plane
    return Formulation(kind, kin, alpha, plane)


_COMPONENTS = {"displacement": ("ux", "uy", "uz"), "velocity": ("vx", "vy", "vz")}


def _bc(r: _Reader, i: int, d: dict, regions: dict[str, Region], dim: int = 3) -> BoundaryCondition:
    key = f"bc[{i}]"
    r.table(d, key, {"region", "type", "ux", "uy", "uz", "vx", "vy", "vz", "value", "normal", "area"},
            {"region", "type"})
    region = d["region"]
    if not isinstance(region, str) or region not in regions:
        r.fail(f"{key}.region", f"unknown region {region!r}; defined regions: {sorted(regions)}")
    kind = r.choice(d, key, "type", ("displacement", "velocity", "symmetry", "traction", "pressure"))
    allowed = {"region", "type"} | {
        "displacement": set(_COMPONENTS["displacement"]), "velocity": set(_COMPONENTS["velocity"]),
        "symmetry": {"normal"}, "traction": {"value", "area"}, "pressure": {"value"}}[kind]
    for k in d:
        if k not in allowed:
            r.fail(f"{key}.{k}", f"not a key of a '{kind}' condition; expected {sorted(allowed - {'region', 'type'})}")
    if kind in _COMPONENTS and dim == 2 and _COMPONENTS[kind][2] in d:
        c = _COMPONENTS[kind][2]
        r.fail(f"{key}.{c}", f"a 2D body (geometry.dimension = 2) has the components {list(_COMPONENTS[kind][:2])}")
    if kind in _COMPONENTS:
        comps = {j: r.function(d[c], f"{key}.{c}", allow_space=True)
                 for j, c in enumerate(_COMPONENTS[kind]) if c in d}
        if not comps:
            r.fail(key, f"a '{kind}' condition needs at least one of {list(_COMPONENTS[kind])}")
        return BoundaryCondition(region, kind, components=comps)
    if kind == "symmetry":
        reg = regions[region]
        if "normal" in d:
            normal = AXES[r.choice(d, key, "normal", _axes(dim))]
        elif reg.kind == "plane":
            normal = AXES[reg.axis]
        else:
            r.fail(f"{key}.normal", f"region '{region}' is not a plane: give normal = "
                   + ("'x', 'y' or 'z'" if dim == 3 else "'x' or 'y'"))
        return BoundaryCondition(region, kind, normal=normal)
    if "value" not in d:
        r.fail(f"{key}.value", "is required but missing")
    if regions[region].kind == "point":
        r.fail(f"{key}.region", f"a {kind} acts on a surface; region '{region}' is a point")
    if kind == "traction":
        v = d["value"]
        if not isinstance(v, list) or len(v) != dim:
            names = "[tx, ty, tz]" if dim == 3 else "[tx, ty] (a 2D body)"
            r.fail(f"{key}.value", f"a traction needs {names} (numbers or formulas in t) [MPa], got {v!r}")
        vec = tuple(r.function(c, f"{key}.value", allow_space=False) for c in v)
        area = r.choice(d, key, "area", ("current", "reference"), "current")
        return BoundaryCondition(region, kind, vector=vec, area=area)
    return BoundaryCondition(region, kind, scalar=r.function(d["value"], f"{key}.value", allow_space=False))


def _time(r: _Reader, d: dict) -> TimeStepping:
    key = "time"
    r.table(d, key, _keys(TimeStepping), {"end", "dt"})
    D = _defaults(TimeStepping)
    start = r.number(d, key, "start", D.start)
    end = r.number(d, key, "end")
    if end <= start:
        r.fail(f"{key}.end", f"must be > time.start ({start}), got {end}")
    dt = r.number(d, key, "dt", positive=True)
    max_cut = r.number(d, key, "max_cutbacks", D.max_cutbacks, nonneg=True, integer=True)
    dt_min = r.number(d, key, "dt_min", dt * 0.5 ** max_cut, positive=True)
    dt_max = r.number(d, key, "dt_max", dt, positive=True)
    if not dt_min <= dt <= dt_max:
        r.fail(f"{key}.dt", f"must satisfy dt_min <= dt <= dt_max, got {dt_min} <= {dt} <= {dt_max}")
    growth = r.number(d, key, "growth", D.growth)
    if growth < 1.0:
        r.fail(f"{key}.growth", f"must be >= 1, got {growth}")
    easy = r.number(d, key, "easy_iterations", D.easy_iterations, positive=True, integer=True)
    bounds = [r.number(d, key, k, getattr(D, k), positive=True)
              for k in ("max_plastic_increment", "max_strain_increment")]
    limit = r.number(d, key, "limit_stiffness", D.limit_stiffness, nonneg=True)
    if limit >= 1.0:
        r.fail(f"{key}.limit_stiffness", f"must be < 1 (a linear response has the stiffness parameter 1), got {limit}")
    control = r.choice(d, key, "control", ("load", "arc_length"), D.control)
    if control == "arc_length" and limit == 0.0:
        r.fail(f"{key}.limit_stiffness", "must be > 0 with time.control = 'arc_length' (an arc-length run ends "
               "at the first step past a limit load, found by this bound), got 0")
    ulps = dt_perturbation()
    if ulps:  # the same shift of every step bound keeps dt_min <= dt <= dt_max
        dt, dt_min, dt_max = (v + ulps * math.ulp(v) for v in (dt, dt_min, dt_max))
    return TimeStepping(end, dt, dt_min, dt_max, max_cut, growth, easy, start, *bounds, limit, control)


#: environment variable: shift every scene's time-step values by this many units in the last place
DT_ULPS_ENV = "PFEMX_DT_ULPS"


def dt_perturbation() -> int:
    """Units in the last place added to ``time.dt``, ``dt_min`` and ``dt_max`` of every scene
    loaded (``PFEMX_DT_ULPS``, an integer; 0 or unset: none).

    Regeneration, cutbacks and contact switches are discrete decisions that the last bits of
    floating point flip; a result that survives this shift does not rest on them. The test
    suite sets it with ``pytest --dt-ulps N``."""
    raw = os.environ.get(DT_ULPS_ENV, "").strip()
    if not raw:
        return 0
    try:
        return int(raw)
    except ValueError:
        raise SceneError(DT_ULPS_ENV, f"expected an integer number of units in the last place, got {raw!r}") from None


def _solver(r: _Reader, d: dict) -> Solver:
    key = "solver"
    r.table(d, key, _keys(Solver))
    D = _defaults(Solver)
    petsc = d.get("petsc", D.petsc)
    if not isinstance(petsc, dict):
        r.fail(f"{key}.petsc", f"expected a table of PETSc options, got {type(petsc).__name__}")
    for k, v in petsc.items():
        if isinstance(v, (dict, list)):
            r.fail(f"{key}.petsc.{k}", f"a PETSc option takes a scalar value, got {v!r}")
    linesearch = r.choice(d, key, "linesearch", ("basic", "bt", "l2", "cp", "nleqerr"), D.linesearch)
    order = d.get("linesearch_order", D.linesearch_order)
    if order is not None and (isinstance(order, bool) or order not in (1, 2, 3)):
        r.fail(f"{key}.linesearch_order", f"expected 1, 2 or 3, got {order!r}")
    if order is not None and linesearch not in ("bt", "cp"):
        r.fail(f"{key}.linesearch_order", f"applies to linesearch = 'bt' or 'cp', not {linesearch!r}")
    linear = r.choice(d, key, "linear", ("mumps", "gamg", "fieldsplit", "custom"), D.linear)
    return Solver(
        rtol=r.number(d, key, "rtol", D.rtol, positive=True), atol=r.number(d, key, "atol", D.atol, positive=True),
        stol=r.number(d, key, "stol", D.stol, nonneg=True),
        max_it=r.number(d, key, "max_it", D.max_it, positive=True, integer=True),
        linesearch=linesearch, linesearch_order=order,
        linear=linear,
        predictor=r.choice(d, key, "predictor", ("previous", "zero"), D.predictor),
        petsc={str(k): v for k, v in petsc.items()},
        max_step=r.number(d, key, "max_step", D.max_step, positive=True),
        penalty_continuation=_continuation(r, d, key, D.penalty_continuation),
        reuse_factorization=_reuse_factorization(r, d, key, D.reuse_factorization, linear),
        lu_precision=_lu_precision(r, d, key, D.lu_precision, linear),
        **_stall(r, d, key, D))


def _stall(r: _Reader, d: dict, key: str, D: Solver) -> dict:
    """``stall_iterations`` (a whole number ≥ 0, below ``max_it``) and ``stall_reduction`` (in (0, 1))."""
    m = r.number(d, key, "stall_iterations", D.stall_iterations, nonneg=True, integer=True)
    rho = r.number(d, key, "stall_reduction", D.stall_reduction, positive=True)
    max_it = d.get("max_it", D.max_it)
    if m and m >= max_it:
        r.fail(f"{key}.stall_iterations", f"must be below max_it = {max_it} (0 turns the stall test off), got {m!r}")
    if rho >= 1.0:
        r.fail(f"{key}.stall_reduction", f"expected a factor in (0, 1) that ‖R‖ must fall by, e.g. 0.5, got {rho!r}")
    if "stall_reduction" in d and not m:
        r.fail(f"{key}.stall_reduction", "needs solver.stall_iterations > 0 (the iterations it applies over)")
    return {"stall_iterations": m, "stall_reduction": float(rho)}


def _lu_precision(r: _Reader, d: dict, key: str, default: str, linear: str) -> str:
    """``lu_precision``: "double" or "single", the second with ``linear = "mumps"`` only."""
    v = r.choice(d, key, "lu_precision", ("double", "single"), default)
    if v == "single" and linear != "mumps":
        r.fail(f"{key}.lu_precision", f"applies to linear = 'mumps' (an LU to factor), not {linear!r}")
    return v


def _reuse_factorization(r: _Reader, d: dict, key: str, default: float, linear: str) -> float:
    """``reuse_factorization``: a fraction in [0, 1), with ``linear = "mumps"`` only."""
    v = r.number(d, key, "reuse_factorization", default, nonneg=True)
    if v >= 1.0:
        r.fail(f"{key}.reuse_factorization", f"expected a fraction in [0, 1) of the last residual, e.g. 0.1, got {v!r}")
    if v > 0 and linear != "mumps":
        r.fail(f"{key}.reuse_factorization", f"applies to linear = 'mumps' (an LU to keep), not {linear!r}")
    return float(v)


def _continuation(r: _Reader, d: dict, key: str, default: tuple) -> tuple:
    """``penalty_continuation``: increasing factors in (0, 1) on the contact penalties."""
    v = d.get("penalty_continuation", list(default))
    full = f"{key}.penalty_continuation"
    if not isinstance(v, list) or not all(isinstance(f, (int, float)) and not isinstance(f, bool) for f in v):
        r.fail(full, f"expected a list of numbers in (0, 1), e.g. [0.01, 0.1], got {v!r}")
    if any(not 0.0 < f < 1.0 for f in v) or any(b <= a for a, b in itertools.pairwise(v)):
        r.fail(full, f"the factors must lie in (0, 1) and increase, got {v!r}")
    return tuple(float(f) for f in v)


def _output(r: _Reader, d: dict, regions: dict[str, Region], dim: int = 3) -> Output:
    key = "output"
    r.table(d, key, _keys(Output))
    D = _defaults(Output)
    fields = r.flag(d, key, "fields", D.fields)
    probes = d.get("probes", D.probes)
    r.table(probes, f"{key}.probes", set(probes) if isinstance(probes, dict) else set())
    pr = {n: _position(r, p, f"{key}.probes.{n}", dim) for n, p in probes.items()}
    reactions = d.get("reactions", list(D.reactions))
    if not isinstance(reactions, list):
        r.fail(f"{key}.reactions", f"expected a list of region names, got {reactions!r}")
    for name in reactions:
        if not isinstance(name, str) or name not in regions:
            r.fail(f"{key}.reactions", f"unknown region {name!r}; defined regions: {sorted(regions)}")
    return Output(r.number(d, key, "interval", D.interval, nonneg=True, integer=True), fields, pr, tuple(reactions),
                  r.number(d, key, "checkpoint", D.checkpoint, nonneg=True, integer=True))


def _plasticity(r: _Reader, d: dict) -> Plasticity:
    """``[plasticity]``: the keys, defaults and rules of the law come from :data:`pfemx.materials.hardening.LAWS`."""
    key = "plasticity"
    if not isinstance(d, dict):
        r.fail(key, f"expected a table, got {type(d).__name__}")
    law = LAWS[r.choice(d, key, "hardening", tuple(LAWS))]
    required = set(law.required)
    r.table(d, key, {"hardening"} | {p.name for p in law.params}, required | {"hardening"})
    p = {q.name: r.number(d, key, q.name, q.default) for q in law.params}
    for rule, message, bad in (("> 0", "must be > 0", lambda v: v <= 0), (">= 0", "must be >= 0", lambda v: v < 0)):
        for q in law.params:
            if q.rule == rule and bad(p[q.name]):
                r.fail(f"{key}.{q.name}", f"{message}, got {p[q.name]}")
    fault = law.check(p) if law.check is not None else None
    if fault is not None:
        r.fail(f"{key}.{fault[0]}", fault[1])
    return Plasticity(law.name, p)


def _thermal(r: _Reader, d: dict, regions: dict[str, Region], material: Material,
             formulation: Formulation) -> Thermal:
    key = "thermal"
    r.table(d, key, _keys(Thermal, bcs="bc"), {"conductivity", "capacity"})
    D = _defaults(Thermal)
    if material.density is None:
        r.fail("material.density", "is required when [thermal] is declared (the heat capacity term ρc θ̇)")
    if formulation.kinematics != "finite":
        r.fail(f"{key}", "thermal coupling is implemented for formulation.kinematics = 'finite' only")
    k = r.number(d, key, "conductivity", nonneg=True)
    c = r.number(d, key, "capacity", positive=True)
    alpha = r.number(d, key, "expansion", D.expansion)
    chi = r.number(d, key, "taylor_quinney", D.taylor_quinney, nonneg=True)
    if chi > 1:
        r.fail(f"{key}.taylor_quinney", f"the fraction of plastic work turned into heat is <= 1, got {chi}")
    t0 = r.number(d, key, "initial_temperature", D.initial_temperature, positive=True)
    tref = r.number(d, key, "reference_temperature", t0, positive=True)  # the field's None: no thermal stress at θ₀
    bcs_raw = d.get("bc", [])
    if not isinstance(bcs_raw, list):
        r.fail(f"{key}.bc", "expected an array of tables [[thermal.bc]]")
    bcs = []
    for i, b in enumerate(bcs_raw):
        bkey = f"{key}.bc[{i}]"
        r.table(b, bkey, {"region", "type", "value"}, {"region", "type", "value"})
        if not isinstance(b["region"], str) or b["region"] not in regions:
            r.fail(f"{bkey}.region", f"unknown region {b['region']!r}; defined regions: {sorted(regions)}")
        if regions[b["region"]].kind == "point":
            r.fail(f"{bkey}.region", f"a thermal condition acts on a surface; region '{b['region']}' is a point")
        kind = r.choice(b, bkey, "type", ("temperature", "flux"))
        bcs.append(ThermalBC(b["region"], kind, r.function(b["value"], f"{bkey}.value", allow_space=False)))
    lumped = r.flag(d, key, "lumped_capacity", D.lumped_capacity)
    volume = r.choice(d, key, "thermoelastic_volume", ("element", "mixed"), D.thermoelastic_volume)
    if volume == "mixed" and formulation.type not in ("u-p", "u-phi"):
        r.fail(f"{key}.thermoelastic_volume", f"'mixed' needs a mixed formulation (u-p or u-phi), "
                                              f"not formulation.type = {formulation.type!r}")
    return Thermal(k, c, alpha, chi, t0, tref, tuple(bcs), lumped, volume)


def _dynamics(r: _Reader, d: dict, material: Material, dim: int = 3) -> Dynamics:
    key = "dynamics"
    r.table(d, key, _keys(Dynamics))
    if material.density is None:
        r.fail("material.density", "is required when [dynamics] is declared (the mass matrix)")
    D = _defaults(Dynamics)
    beta = r.number(d, key, "beta", D.beta, positive=True)
    gamma = r.number(d, key, "gamma", D.gamma, positive=True)
    if gamma < 0.5 or beta < 0.25 * (0.5 + gamma) ** 2 - 1e-12:
        r.fail(f"{key}.beta", f"Newmark with beta = {beta}, gamma = {gamma} is not unconditionally stable: "
               "need gamma >= 0.5 and beta >= (0.5 + gamma)^2 / 4")
    v0 = D.initial_velocity
    if "initial_velocity" in d:
        v = d["initial_velocity"]
        if not isinstance(v, list) or len(v) != dim:
            names = "[vx, vy, vz]" if dim == 3 else "[vx, vy] (a 2D body)"
            r.fail(f"{key}.initial_velocity",
                   f"expected {names} (numbers or formulas in x, y, z) [mm/s], got {v!r}")
        v0 = tuple(r.function(c, f"{key}.initial_velocity", allow_space=True, role="initial") for c in v)
    return Dynamics(beta, gamma, v0)


def _contact(r: _Reader, d: dict, regions: dict[str, Region],
             dim: int = 3) -> tuple[tuple[Wall, ...], tuple[Tool, ...]]:
    """``[contact]``: walls (``dim`` components for point and normal) and tools (3D bodies only)."""
    key = "contact"
    r.table(d, key, {"wall", "tool"})
    if "wall" not in d and "tool" not in d:
        r.fail(key, "declares no contact body: expected [[contact.wall]] or [[contact.tool]] tables")
    for kind in ("wall", "tool"):
        if kind in d and (not isinstance(d[kind], list) or not d[kind]):
            r.fail(f"{key}.{kind}", f"expected an array of tables [[contact.{kind}]]")
    walls = tuple(_wall(r, f"{key}.wall[{i}]", i, w, regions, dim) for i, w in enumerate(d.get("wall", [])))
    tools = tuple(_tool(r, f"{key}.tool[{i}]", i, w, regions, dim) for i, w in enumerate(d.get("tool", [])))
    if len({w.name for w in walls}) != len(walls):
        r.fail(f"{key}.wall", "wall names must be distinct")
    if len({t.name for t in tools}) != len(tools):
        r.fail(f"{key}.tool", "tool names must be distinct")
    return walls, tools


def _contact_name(r: _Reader, wkey: str, w: dict, default: str) -> str:
    name = w.get("name", default)
    if not isinstance(name, str) or not name.isidentifier():
        r.fail(f"{wkey}.name", f"expected a name made of letters, digits and _, got {name!r}")
    return name


def _contact_region(r: _Reader, wkey: str, w: dict, regions: dict[str, Region]) -> str | None:
    region = w.get("region")
    if region is not None and region not in regions:
        r.fail(f"{wkey}.region", f"unknown region {region!r}; defined regions: {sorted(regions)}")
    return region


def _contact_penalty(r: _Reader, wkey: str, w: dict, cls) -> tuple[float | None, float]:
    """``penalty`` (None: from ``penalty_factor``) and ``penalty_factor`` of a wall or tool (``cls``)."""
    D = _defaults(cls)
    penalty = r.number(w, wkey, "penalty", D.penalty)
    if penalty is not None and penalty <= 0:
        r.fail(f"{wkey}.penalty", f"must be > 0 [N/mm^3], got {penalty}")
    return penalty, r.number(w, wkey, "penalty_factor", D.penalty_factor, positive=True)


def _augmentation(r: _Reader, wkey: str, w: dict, cls) -> tuple[bool, float | None]:
    """``augmented`` and ``max_penetration`` of a wall or tool (``cls``)."""
    D = _defaults(cls)
    augmented = r.flag(w, wkey, "augmented", D.augmented)
    bound = r.number(w, wkey, "max_penetration", D.max_penetration)
    if bound is not None and bound <= 0:
        r.fail(f"{wkey}.max_penetration", f"must be > 0 [mm], got {bound}")
    if bound is not None and not augmented:
        r.fail(f"{wkey}.max_penetration", "bounds the penetration by updating the contact multipliers: "
                                          "it needs augmented = true")
    return augmented, bound


def _wall(r: _Reader, wkey: str, i: int, w: dict, regions: dict[str, Region], dim: int = 3) -> Wall:
    r.table(w, wkey, _keys(Wall), {"point", "normal"})
    name = _contact_name(r, wkey, w, f"wall{i}")
    normal = r.vector(w["normal"], f"{wkey}.normal", dim)
    if sum(c * c for c in normal) < 1e-24:
        r.fail(f"{wkey}.normal", "must not be the zero vector")
    region = _contact_region(r, wkey, w, regions)
    penalty, factor = _contact_penalty(r, wkey, w, Wall)
    augmented, bound = _augmentation(r, wkey, w, Wall)
    return Wall(name, r.vector(w["point"], f"{wkey}.point", dim), normal, penalty, factor, region, augmented, bound)


def _tool(r: _Reader, wkey: str, i: int, w: dict, regions: dict[str, Region], dim: int = 3) -> Tool:
    """One ``[[contact.tool]]``: the rules of :class:`pfemx.tools.CuttingTool`, checked key by key.

    On a 2D body (``dim`` 2, plane strain) the tool is its profile in the plane: ``tip``,
    ``cutting_direction``, ``feed_direction`` and ``velocity`` have two components (stored with
    z = 0, the kernel's prism along z), and ``width``/``inclination`` do not apply."""
    r.table(w, wkey, _keys(Tool), {"radius", "rake_angle", "flank_angle", "tip", "cutting_direction", "feed_direction"})
    if dim == 2:
        for k in ("width", "inclination"):
            if k in w:
                r.fail(f"{wkey}.{k}", "does not apply to a 2D body (geometry.dimension = 2): its tool is the "
                       "profile in the plane, of infinite width and no inclination; remove the key")

    def vector(v, full):
        if dim == 2:
            return r.vector(v, full, 2) + (0.0,)
        return r.vector(v, full)
    D = _defaults(Tool)
    name = _contact_name(r, wkey, w, f"tool{i}")
    radius = r.number(w, wkey, "radius", positive=True)
    angles = {}
    for a in ("rake_angle", "flank_angle"):
        angles[a] = r.number(w, wkey, a)
        if not -90.0 < angles[a] < 90.0:
            r.fail(f"{wkey}.{a}", f"must lie in (-90, 90) degrees, got {angles[a]}")
    beta = 90.0 - angles["rake_angle"] - angles["flank_angle"]
    if not 0.0 < beta < 180.0:
        r.fail(f"{wkey}.flank_angle",
               f"wedge angle 90 - rake_angle - flank_angle = {beta} degrees must lie in (0, 180)")
    dirs = {}
    for a in ("cutting_direction", "feed_direction"):
        dirs[a] = vector(w[a], f"{wkey}.{a}")
        if math.hypot(*dirs[a]) < 1e-12:
            r.fail(f"{wkey}.{a}", "must not be the zero vector")
    c, f = dirs["cutting_direction"], dirs["feed_direction"]
    cos_cf = sum(a * b for a, b in zip(c, f, strict=True)) / (math.hypot(*c) * math.hypot(*f))
    if abs(cos_cf) > 1e-9:
        r.fail(f"{wkey}.feed_direction", f"must be orthogonal to cutting_direction (cosine of the angle {cos_cf:.3g})")
    width = r.number(w, wkey, "width", D.width)
    if width is not None and width <= 0:
        r.fail(f"{wkey}.width", f"must be > 0 [mm] (omit it for a tool of infinite width), got {width}")
    inclination = r.number(w, wkey, "inclination", D.inclination)
    if not -90.0 < inclination < 90.0:
        r.fail(f"{wkey}.inclination", f"must lie in (-90, 90) degrees, got {inclination}")
    velocity = vector(w["velocity"], f"{wkey}.velocity") if "velocity" in w else D.velocity
    region = _contact_region(r, wkey, w, regions)
    penalty, factor = _contact_penalty(r, wkey, w, Tool)
    mu = r.number(w, wkey, "friction", D.friction, nonneg=True)
    eps_t = r.number(w, wkey, "tangential_penalty", D.tangential_penalty)
    if eps_t is not None and eps_t <= 0:
        r.fail(f"{wkey}.tangential_penalty", f"must be > 0 [N/mm^3] (omit it for the normal penalty), got {eps_t}")
    share = r.number(w, wkey, "heat_partition", D.heat_partition)
    if not 0.0 <= share <= 1.0:
        r.fail(f"{wkey}.heat_partition", f"the fraction of the frictional power that heats the workpiece must lie "
                                         f"in [0, 1], got {share}")
    active_set = r.choice(w, wkey, "active_set", ("iterate", "frozen", "grow"), D.active_set)
    set_tol = r.number(w, wkey, "active_set_tolerance", D.active_set_tolerance)
    if not 0.0 < set_tol < 1.0:
        r.fail(f"{wkey}.active_set_tolerance", f"must lie in (0, 1) (a fraction of the peak contact pressure), "
                                               f"got {set_tol}")
    if "active_set_tolerance" in w and active_set == "iterate":
        r.fail(f"{wkey}.active_set_tolerance", "is the tolerance of a frozen contact set: it needs "
                                               "active_set = \"frozen\" or \"grow\"")
    return Tool(name, radius, angles["rake_angle"], angles["flank_angle"], vector(w["tip"], f"{wkey}.tip"), c, f,
                width, inclination, velocity, penalty, factor, region, mu, eps_t, share,
                *_augmentation(r, wkey, w, Tool), active_set, set_tol)


def _size_keys(r: _Reader, d: dict, key: str, D: Remesh, h_max: float | None, tools: tuple) -> dict:
    """The size-field and error-estimator keys of ``[remesh]``, checked."""
    out = {name: r.number(d, key, name, getattr(D, name), positive=True)
           for name in ("size_edge", "size_far", "size_zone", "size_work")}
    out["size_slope"] = r.number(d, key, "size_slope", D.size_slope, nonneg=True)
    out["size_band"] = r.number(d, key, "size_band", D.size_band, nonneg=True)
    out["size_grading"] = r.number(d, key, "size_grading", D.size_grading)
    out["size_profile"] = r.flag(d, key, "size_profile", D.size_profile)
    out["zz_field"] = r.choice(d, key, "zz_field", ("ep", "stress"), D.zz_field)
    out["zz_tolerance"] = r.number(d, key, "zz_tolerance", D.zz_tolerance, positive=True)
    out["coarsen"] = r.number(d, key, "coarsen", D.coarsen)
    if out["coarsen"] is not None and not 0.0 < out["coarsen"] <= 1.0:
        r.fail(f"{key}.coarsen", f"must be in (0, 1] (a fraction of the size field), got {out['coarsen']}")
    if out["size_grading"] <= 1.0:
        r.fail(f"{key}.size_grading", f"must be > 1 (the largest neighbour size ratio), got {out['size_grading']}")
    if (out["size_zone"] is None) != (out["size_work"] is None):
        given, missing = ("size_zone", "size_work") if out["size_zone"] is not None else ("size_work", "size_zone")
        r.fail(f"{key}.{given}", f"needs {key}.{missing} (the zone's size [mm] and its plastic-work threshold [MPa])")
    if out["size_band"] > 0.0 and out["size_edge"] is None:
        r.fail(f"{key}.size_band", "needs remesh.size_edge (the size held within the band around the edge [mm])")
    if (out["size_edge"] is not None or out["size_profile"]) and not tools:
        name = "size_edge" if out["size_edge"] is not None else "size_profile"
        r.fail(f"{key}.{name}", "needs a cutting tool ([[contact.tool]]): it refers to the tool's edge")
    far = out["size_far"] if out["size_far"] is not None else h_max
    for name in ("size_edge", "size_zone"):
        if out[name] is not None and far is not None and out[name] > far:
            r.fail(f"{key}.{name}", f"must be at most size_far = {far} [mm], got {out[name]}")
    return out


def _remesh(r: _Reader, d: dict, formulation: Formulation, tools: tuple = ()) -> Remesh:
    key = "remesh"
    r.table(d, key, _keys(Remesh))
    if formulation.kinematics != "finite":
        r.fail(key, "remeshing moves particles with the body: it needs formulation.kinematics = 'finite'")
    D = _defaults(Remesh)
    reconnect = r.flag(d, key, "reconnect", D.reconnect)
    alpha = r.number(d, key, "alpha", D.alpha)
    if alpha is not None and not 0.8 < alpha < 10.0:
        r.fail(f"{key}.alpha",
               f"expected a number in (0.8, 10) (R_e < alpha h; a cubic grid needs > 0.87), got {alpha}")
    refine_boundary = r.flag(d, key, "refine_boundary", D.refine_boundary)
    h_max = r.number(d, key, "h_max", D.h_max)
    if h_max is not None and h_max <= 0:
        r.fail(f"{key}.h_max", f"must be > 0 [mm], got {h_max}")
    work = r.number(d, key, "plastic_work", D.plastic_work)
    if work is not None and work <= 0:
        r.fail(f"{key}.plastic_work", f"must be > 0 [MPa], got {work}")
    h_min = r.number(d, key, "h_min", D.h_min)
    if h_min is not None and h_min <= 0:
        r.fail(f"{key}.h_min", f"must be > 0 [mm], got {h_min}")
    if h_min is not None and h_max is not None and h_min >= h_max:
        r.fail(f"{key}.h_min", f"must be below h_max = {h_max} [mm], got {h_min}")
    frac = r.number(d, key, "remove_fraction", D.remove_fraction, nonneg=True)
    if frac >= 1.0:
        r.fail(f"{key}.remove_fraction", f"must be in [0, 1), got {frac}")
    q = r.number(d, key, "min_quality", D.min_quality, nonneg=True)
    if q >= 1.0:
        r.fail(f"{key}.min_quality", f"a radius ratio is at most 1; got {q}")
    return Remesh(every=r.number(d, key, "every", D.every, positive=True, integer=True), h_max=h_max,
                  h_factor=r.number(d, key, "h_factor", D.h_factor, positive=True), plastic_work=work,
                  remove_fraction=frac, smooth_threshold=r.number(d, key, "smooth_threshold", D.smooth_threshold,
                                                                  nonneg=True),
                  min_quality=q, reconnect=reconnect, refine_boundary=refine_boundary, alpha=alpha,
                  transfer=r.choice(d, key, "transfer", ("closest", "sampled", "nodal"), D.transfer), h_min=h_min,
                  **_size_keys(r, d, key, D, h_max, tools))


def scene_from_dict(raw: dict, *, source: str | None = None, text: str | None = None,
                    base_dir: str = ".") -> Scene:
    """Validate a scene given as a (TOML-shaped) dict; raises :class:`SceneError` on the first fault."""
    r = _Reader(text, source)
    for k in raw:
        if k in PLANNED_SECTIONS:
            r.fail(k, f"declares {PLANNED_SECTIONS[k]}, which this version of pfemx does not provide yet")
        if k not in TOP_KEYS and k not in SECTIONS:
            r.fail(k, f"unknown section; expected one of {sorted(TOP_KEYS | set(SECTIONS))}")
    for k in ("geometry", "material", "formulation", "time"):
        if k not in raw:
            r.fail(k, "section is required but missing")
    title = raw.get("title", Path(source).stem if source else "scene")
    if not isinstance(title, str):
        r.fail("title", f"expected a string, got {title!r}")
    geometry = _geometry(r, raw["geometry"])
    regions_raw = raw.get("regions", {})
    r.table(regions_raw, "regions", set(regions_raw) if isinstance(regions_raw, dict) else set())
    regions = {n: _region(r, n, v, geometry) for n, v in regions_raw.items()}
    _check_combinations(r, regions)
    material = _material(r, raw["material"])
    formulation = _formulation(r, raw["formulation"], material, geometry.dimension)
    bcs_raw = raw.get("bc", [])
    if not isinstance(bcs_raw, list):
        r.fail("bc", "expected an array of tables [[bc]]")
    bcs = tuple(_bc(r, i, b, regions, geometry.dimension) for i, b in enumerate(bcs_raw))
    _check_dirichlet(r, bcs_raw, bcs, regions)
    time = _time(r, raw["time"])
    solver = _solver(r, raw.get("solver", {}))
    if solver.linear == "fieldsplit" and formulation.type != "u-p":
        r.fail("solver.linear", f"'fieldsplit' splits the u-p saddle point; formulation.type is {formulation.type!r}")
    if geometry.dimension == 2:
        _check_2d(r, raw, solver, geometry, formulation)
    _check_size(r, geometry, formulation, solver)
    output = _output(r, raw.get("output", {}), regions, geometry.dimension)
    plasticity = _plasticity(r, raw["plasticity"]) if "plasticity" in raw else None
    thermal = _thermal(r, raw["thermal"], regions, material, formulation) if "thermal" in raw else None
    dynamics = _dynamics(r, raw["dynamics"], material, geometry.dimension) if "dynamics" in raw else None
    walls, tools = _contact(r, raw["contact"], regions, geometry.dimension) if "contact" in raw else ((), ())
    remesh = _remesh(r, raw["remesh"], formulation, tools) if "remesh" in raw else None
    sections = {name: parse(raw[name], fail=r.fail) for name, parse in SECTIONS.items() if name in raw}
    _check_functions(r, geometry, time)
    if time.control == "arc_length":
        _check_arc_length(r, raw, bcs, time)
    return Scene(title, geometry, regions, material, formulation, bcs, time, solver, output,
                 plasticity, thermal, dynamics, walls, remesh, tools=tools, sections=sections, raw=copy.deepcopy(raw),
                 source=source, base_dir=base_dir)


# ---------------------------------------------------------------------------------------- arc-length control
def _check_arc_length(r: _Reader, raw: dict, bcs: tuple[BoundaryCondition, ...], time: TimeStepping) -> None:
    """``time.control = "arc_length"`` scales one load pattern by the factor λ, so: every traction and
    pressure is proportional to t − time.start (checked at the run's sample times to 1e-12 of its
    largest value), at least one exists, every displacement or velocity is the number 0 (a clamp)
    or a symmetry, and no section gives the time a physical meaning ([dynamics], [thermal]) or
    changes the mesh or the contact set ([remesh], [contact])."""
    for name in ("dynamics", "thermal", "remesh", "contact"):
        if name in raw:
            r.fail("time.control", f"'arc_length' scales the loads by an unknown factor; [{name}] is not supported "
                   "with it (use time.control = 'load')")
    times = _sample_times(time)
    span = time.end - time.start
    loads = 0
    for i, bc in enumerate(bcs):
        if bc.type in _COMPONENTS:
            for j, fn in bc.components.items():
                if fn.constant != 0.0:
                    r.fail(f"bc[{i}].{_COMPONENTS[bc.type][j]}", "with time.control = 'arc_length' a prescribed "
                           "displacement or velocity must be the number 0 (scale a load instead), got "
                           f"{fn.text!r}")
        elif bc.type in ("traction", "pressure"):
            loads += 1
            for fn in (bc.vector if bc.type == "traction" else (bc.scalar,)):
                values = np.array([fn(t) for t in times])
                pattern = fn(time.end) * (times - time.start) / span
                if np.max(np.abs(values - pattern)) > 1e-12 * max(np.max(np.abs(values)), 1e-300):
                    r.fail(f"bc[{i}].value", "with time.control = 'arc_length' a load must be proportional to "
                           f"t - time.start (one pattern scaled by the load factor), got {fn.text!r}")
    if loads == 0:
        r.fail("time.control", "'arc_length' scales the traction and pressure loads; the scene has none")


def _check_2d(r: _Reader, raw: dict, solver: Solver, geometry: Geometry, formulation: Formulation) -> None:
    """Refuse what a 2D body (``geometry.dimension = 2``) does not support yet, on the key that asks for it,
    and an axisymmetric box reaching x < 0 (x is the radius; a gmsh body is checked once meshed)."""
    if formulation.plane == "axisymmetric" and geometry.type == "box" and geometry.lower[0] < 0:
        r.fail("geometry.lower", f"an axisymmetric body lies in x >= 0 (x is the radius), got x = {geometry.lower[0]}")
    if formulation.plane == "axisymmetric" and "tool" in raw.get("contact", {}):
        r.fail("contact.tool", "a cutting tool needs a plane-strain or 3D body (its profile is a prism along z); "
               "set formulation.plane = 'strain', or use a [[contact.wall]] in axisymmetry")


# ---------------------------------------------------------------------------------------- Dirichlet overlaps
def _check_dirichlet(r: _Reader, bcs_raw: list, bcs: tuple[BoundaryCondition, ...], regions: dict[str, Region]):
    """Refuse two Dirichlet conditions (displacement, velocity, symmetry) that give one component
    of the same particles different values: DOLFINx would apply the last one silently.

    Decided without the mesh: the same region, two regions with the same selector, or any
    boundary region and an ``all`` region (a point region may lie inside the body, so only the same
    point counts). Equal prescriptions (the same formula text, or both zero: a symmetry is u_n = 0,
    a zero velocity keeps u = 0) agree on the overlap and are accepted.
    """
    seen: list[tuple[int, str, int, tuple, str]] = []  # (bc index, region, component, prescription, description)
    for i, bc in enumerate(bcs):
        if bc.type == "symmetry":
            key = f"bc[{i}].normal" if "normal" in bcs_raw[i] else f"bc[{i}]"
            items = [(bc.normal, key, ("zero",), f"symmetry (u_{'xyz'[bc.normal]} = 0)")]
        elif bc.type in _COMPONENTS:
            names = _COMPONENTS[bc.type]
            items = [(j, f"bc[{i}].{names[j]}", _prescription(bc.type, fn), _describe(names[j], fn))
                     for j, fn in bc.components.items()]
        else:
            continue
        region = regions[bc.region]
        for j, key, value, text in items:
            for k, other, j_k, value_k, text_k in seen:
                if j_k != j or value_k == value or not _overlap(region, regions[other]):
                    continue
                if other == bc.region:
                    where = f"which bc[{k}] already prescribes"
                elif _selector(region) == _selector(regions[other]):
                    where = f"which selects the same as region '{other}', where bc[{k}] already prescribes it"
                else:
                    whole = bc.region if _whole(region) else other
                    where = (f"which overlaps region '{other}' ('{whole}' is the whole boundary), "
                             f"where bc[{k}] already prescribes it")
                r.fail(key, f"prescribes u_{'xyz'[j]} on region '{bc.region}', {where} ({text_k} there, {text} "
                       "here): give each component of a particle one value")
            seen.append((i, bc.region, j, value, text))


def _selector(region: Region) -> tuple:
    """What a region selects, without its name and tolerance (a smaller tol selects a subset)."""
    return tuple(getattr(region, f.name) for f in dataclasses.fields(region) if f.name not in ("name", "tol"))


def _overlap(a: Region, b: Region) -> bool:
    """Regions that surely share particles: the same selector, or a boundary region and the whole boundary."""
    if a.kind == "point" or b.kind == "point":
        return _selector(a) == _selector(b)
    return _whole(a) or _whole(b) or _selector(a) == _selector(b)


def _whole(region: Region) -> bool:
    """A region that is the whole boundary: ``all`` not narrowed by a filter or a combination."""
    return region.kind == "all" and region.normal is None and not region.references


def _prescription(kind: str, fn: ScalarFunction) -> tuple:
    """A comparable form of a prescribed value: ("zero",) for u = 0 or v = 0, else the kind and the
    number, table or formula (its syntax tree, so spacing does not matter)."""
    value = fn.constant
    if fn.constant is None and fn.table is None:
        tree = ast.parse(fn.text, mode="eval").body
        if not isinstance(tree, ast.Constant):
            return (kind, ast.dump(tree))
        value = float(tree.value)
    if value == 0.0:
        return ("zero",)
    return (kind, value) if value is not None else (kind, fn.table)


def _describe(name: str, fn: ScalarFunction) -> str:
    """``u_x = '10.0*t'`` for a message (``ux`` → ``u_x``)."""
    text = fn.text if fn.constant is not None else "a table" if fn.table is not None else f"'{fn.text}'"
    return f"{name[0]}_{name[1]} = {text}"


# ---------------------------------------------------------------------------------------- formulas sampled at load
#: times at which a function of time is sampled at load: evenly over [time.start, time.end], ends included,
#: and the nominal step grid (time.start + k dt and its midpoints, where velocities are taken) up to MAX_STEP_SAMPLES
SAMPLE_TIMES = 65
MAX_STEP_SAMPLES = 10000


def _sample_times(time: TimeStepping) -> np.ndarray:
    """The times [s] at which the run's functions are sampled at load (see SAMPLE_TIMES)."""
    steps = min(math.ceil((time.end - time.start) / time.dt), MAX_STEP_SAMPLES)
    grid = time.start + time.dt * np.arange(0.5, steps + 0.5, 0.5)
    grid = grid[grid <= time.end]
    return np.unique(np.concatenate([np.linspace(time.start, time.end, SAMPLE_TIMES), grid]))


def _sample_points(g: Geometry) -> np.ndarray | None:
    """``(3, n)`` points of the generated body [mm], before ``transform``: the corners and the centre
    of a box or mapped box; the axis and the rim of a cylinder (sector) at both ends and at mid-length.
    All are mesh nodes or inside the body. ``None`` for a gmsh file, which is not read at load."""
    if g.type == "box":
        pad = (0.0,) * (3 - g.dimension)  # a 2D body lies in z = 0
        lo, up = np.array(g.lower + pad), np.array(g.upper + pad)
        corners = [[(lo, up)[(k >> a) & 1][a] for a in range(3)] for k in range(8)]
        return np.array([*corners, 0.5 * (lo + up)]).T
    if g.type == "mapped_box":
        c = np.array(g.corners)
        return np.vstack([c, c.mean(axis=0)]).T
    if g.type == "cylinder":
        axis = AXES[g.axis]
        # the sector starts on e1 and turns towards e2 (as gmsh orients it; docs/scenes.md, geometry)
        e1, e2 = {2: ((1, 0, 0), (0, 1, 0)), 1: ((0, 0, 1), (1, 0, 0)), 0: ((0, 0, 1), (0, -1, 0))}[axis]
        angles = np.deg2rad([0.0, 90.0, 180.0, 270.0] if g.sector == 360.0 else [0.0, g.sector / 2, g.sector])
        pts = []
        for s in (0.0, 0.5 * g.length, g.length):
            centre = np.zeros(3)
            centre[axis] = s
            pts.append(centre)
            pts += [centre + g.radius * (np.cos(a) * np.array(e1) + np.sin(a) * np.array(e2)) for a in angles]
        return np.array(pts).T
    return None


def _check_functions(r: _Reader, geometry: Geometry, time: TimeStepping) -> None:
    """Sample every function where the run evaluates it and refuse one that is not finite there
    (a division by zero, the log or square root of a negative, an overflow), naming the time and
    point. Conditions are sampled at _sample_times (65 in [time.start, time.end], the step grid), on the initial
    body's sample points if they depend on x, y, z; ``geometry.transform`` at t = 0 on the generated
    mesh's points; ``dynamics.initial_velocity`` at t = 0. A gmsh body is not known at load: its
    formulas in x, y, z are evaluated (to catch what cannot be evaluated) but not judged in space."""
    times = _sample_times(time)
    generated = _sample_points(geometry)
    # the transform first: every other function of space is sampled on the transformed points
    order = sorted(r.functions, key=lambda item: item[2] != "transform")
    initial = generated
    for key, fn, role in order:
        if role != "transform" and initial is generated and geometry.transform is not None and generated is not None:
            # a 2D body's transform gives x', y' (z stays 0)
            initial = np.vstack([f(0.0, generated) for f in geometry.transform]
                                + [generated[len(geometry.transform):]])
        points = generated if role == "transform" else initial
        at = times if role == "run" else np.zeros(1)
        judged = points is not None or not fn.uses_space
        if fn.uses_space and points is None:
            points = np.zeros((3, 2))  # stand-in points: only whether the formula evaluates on arrays
        try:
            bad = first_nonfinite(fn, at, points if fn.uses_space else None)
        except ValueError as err:
            r.fail(key, str(err))
        if bad is not None and judged:
            t, p = bad
            where = f"t = {t:g} s" + ("" if p is None else f", (x, y, z) = ({p[0]:g}, {p[1]:g}, {p[2]:g}) mm")
            r.fail(key, f"the formula '{fn.text}' is not finite at {where} (a division by zero, the log or "
                   "square root of a negative, or an overflow)")


# ---------------------------------------------------------------------------------------- size and memory
#: memory of a serial run by the rule of docs/scenes.md ("Size and memory") [bytes]: BASE_BYTES for
#: Python, DOLFINx and the compiled forms, plus for N mechanical dofs either LU_BYTES × N^(4/3) (MUMPS:
#: the LU fill of a 3D mesh grows like N^(4/3) under nested dissection) or ITERATIVE_BYTES[linear] × N.
#: Calibrated on the peak RSS of one step of a box under uniaxial stretch (tests/scenes.py), serial,
#: DOLFINx 0.11 / PETSc 3.25: u-p with MUMPS 8.8k–62.5k dofs: 0.48–0.50 kB × N^(4/3) beyond 178 MB;
#: u with GAMG 2.7 kB/dof, u-p with fieldsplit 4.8–5.0 kB/dof (14.7k–62.5k dofs).
BASE_BYTES = 180e6
LU_BYTES = 500.0
#: "custom" PETSc options may or may not factorize: the smallest rule, so that only a sure excess is refused
ITERATIVE_BYTES = {"gamg": 3000.0, "fieldsplit": 5000.0, "custom": 3000.0}
#: environment variable: the memory [GB] a run may use, instead of this machine's physical memory
MEMORY_ENV = "PFEMX_MEMORY_GB"


@dataclass(frozen=True)
class SizeEstimate:
    """Pre-flight size of the initial mesh: tetrahedra, particles (mesh nodes), mechanical dofs and the
    memory of a serial run [bytes] by the rule above. ``exact``: cells and particles are counts (box,
    mapped_box), not the cylinder's estimate from its volume."""

    cells: int
    particles: int
    dofs: int
    memory: float
    exact: bool


def estimate_size(geometry: Geometry, formulation: Formulation, linear: str = "mumps") -> SizeEstimate | None:
    """Size of the initial mesh of ``geometry`` and memory of the run; ``None`` for a gmsh file.

    A box of n_x × n_y × n_z divisions has 6 n_x n_y n_z tetrahedra and (n_x+1)(n_y+1)(n_z+1)
    particles (2D: 2 n_x n_y triangles and (n_x+1)(n_y+1) particles); a cylinder (sector) of
    volume V and surface A meshed by gmsh with size h about 5 V / h³ tetrahedra and 1/6 of them
    + 0.6 A / h² particles (gmsh 4.15, h ≤ radius / 4: within 12 %; a coarser mesh has more
    tetrahedra than that, gmsh resolving the curvature).
    Dofs: 3 per particle for ``u``, 4 for ``u-p`` and ``u-phi`` (one less in 2D). The memory is
    that of the mechanical system (a thermal field adds its own scalar system, ~1/16 of the u-p
    matrix).
    """
    if geometry.type == "box" and geometry.dimension == 2:
        nx, ny = geometry.divisions
        cells, particles, exact = 2 * nx * ny, (nx + 1) * (ny + 1), True
    elif geometry.type in ("box", "mapped_box"):
        nx, ny, nz = geometry.divisions
        cells, particles, exact = 6 * nx * ny * nz, (nx + 1) * (ny + 1) * (nz + 1), True
    elif geometry.type == "cylinder":
        R, L, h, share = geometry.radius, geometry.length, geometry.size, geometry.sector / 360.0
        volume = math.pi * R**2 * L * share
        area = 2 * math.pi * R * L * share + 2 * math.pi * R**2 * share + (2 * R * L if share < 1 else 0.0)
        cells = max(1, math.ceil(5.0 * volume / h**3))
        particles, exact = max(4, math.ceil(cells / 6 + 0.6 * area / h**2)), False
    else:
        return None
    dofs = particles * (geometry.dimension + (formulation.type != "u"))
    per_dof = LU_BYTES * float(dofs) ** (1.0 / 3.0) if linear == "mumps" else ITERATIVE_BYTES[linear]
    return SizeEstimate(cells, particles, dofs, BASE_BYTES + per_dof * dofs, exact)


def physical_memory() -> float | None:
    """Bytes a run may use: ``PFEMX_MEMORY_GB`` if set, else this machine's physical memory (None if unknown)."""
    raw = os.environ.get(MEMORY_ENV, "").strip()
    if raw:
        try:
            gb = float(raw)
        except ValueError:
            gb = -1.0
        if not (math.isfinite(gb) and gb > 0):
            raise SceneError(MEMORY_ENV, f"expected a memory in GB > 0, got {raw!r}")
        return gb * 1e9
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):  # not a POSIX system
        return None


def format_bytes(b: float) -> str:
    """``1.5 GB``: bytes in decimal units, 3 significant digits."""
    for unit, size in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b / 1e3:.3g} kB"


def _check_size(r: _Reader, geometry: Geometry, formulation: Formulation, solver: Solver) -> None:
    """Refuse a mesh whose run would need more memory than the machine has (before any meshing)."""
    est = estimate_size(geometry, formulation, solver.linear)
    available = physical_memory()
    if est is None or available is None or est.memory <= available:
        return
    key, what = ("geometry.size", "a larger size") if geometry.type == "cylinder" else \
        ("geometry.divisions", "fewer divisions")
    about = "" if est.exact else "about "
    cells = "tetrahedra" if geometry.dimension == 3 else "triangles"
    r.fail(key, f"the initial mesh would have {about}{est.cells:.3g} {cells}, {est.particles:.3g} particles and "
           f"{est.dofs:.3g} dofs ({formulation.type}): a run needs about {format_bytes(est.memory)} "
           f"(docs/scenes.md, 'Size and memory'), more than the {format_bytes(available)} "
           f"{'set by ' + MEMORY_ENV if os.environ.get(MEMORY_ENV, '').strip() else 'of this machine'}; use {what}")
