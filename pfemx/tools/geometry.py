"""Parametric rigid tools: closest-point projection, signed gap and penalty contact (seed §3, eqs. 36–41).

The seed does not mesh the cutter. It describes it by three parameters, the tip radius R, the
rake angle γ and the flank (clearance) angle α, i.e. two planes joined tangentially by a
circular tip, a cylinder in 3D (§3.1–3.2, Figs. 2–4). This module is that description as
vectorised numpy kernels over particle arrays x (n, 3) [mm]:

* the **signed distance** g(x) of the tool surface, positive outside the tool and negative
  inside (penetration). It is the normal gap of eq. (36) with the opposite sign:
  g_N^seed = −(x − x̄)·n = −g;
* its **gradient** ∇g = n, the outward unit normal of the tool at the closest point x̄ = x − g n;
* the **zone** of x̄: 0 rake face, 1 flank face, 2 tip cylinder, 3 side faces and their edges
  (finite width only), i.e. the partition of Fig. 4;
* its **Hessian** ∇∇g = ∂n/∂x, the curvature term of the consistent contact stiffness
  (eq. 40): zero on the flat faces and (1 − a⊗a − n⊗n)/(R + g) on the tip cylinder of axis a.

Tool frame (the 2D profile of Fig. 3). ``cutting_direction`` c is the direction in which the
tool moves relative to the workpiece; ``feed_direction`` f ⟂ c points from the tool tip
through the uncut chip layer, towards the free surface of the workpiece: the rake face rises
along +f, the flank face looks at the machined surface (−f side). The profile lies in the
plane spanned by c and f; the cutting edge (the tip cylinder's axis) is a = c × f. An
inclination λ (oblique cutting) turns the whole tool by λ about f, the normal of the machined
surface, so the edge becomes a_λ = cos λ a + sin λ c, and γ, α are the normal rake and
clearance angles measured in the plane normal to the edge (spanned by c_λ = cos λ c − sin λ a
and f). In the profile coordinates (y₁ along c_λ, y₂ along f, origin at the tip centre C):

    rake face:  n_r = ( cos γ,  sin γ),  along the face t_r = (−sin γ, cos γ)
    flank face: n_f = (−sin α, −cos α),  along the face t_f = (−cos α, sin α)

and the tool is the wedge {y : n_r·y ≤ 0, n_f·y ≤ 0} (wedge angle β = 90° − γ − α) grown by
R, so that both faces touch the tip circle tangentially. A finite ``width`` w cuts it to the
slab |a_λ·(x − C)| ≤ w/2, centred on the tip centre.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property
from typing import NamedTuple

import numpy as np

__all__ = ["CuttingTool", "Projection", "RigidPlane", "Zone", "contributory_area", "default_penalty",
           "penalty_force_and_stiffness"]


class Zone(IntEnum):
    """Contact zone of the closest point (seed Fig. 4), as stored in :attr:`Projection.zone`."""

    RAKE = 0
    FLANK = 1
    TIP = 2
    SIDE = 3  # side faces of a tool of finite width and the edges where they meet the profile


class Projection(NamedTuple):
    """Closest-point projection of n points onto a rigid surface.

    Attributes:
        gap: signed distance g (n,) [mm], > 0 outside, < 0 penetration (= −g_N of eq. 36).
        normal: outward unit normal n = ∇g of the tool at the closest point (n, 3).
        zone: :class:`Zone` of the closest point (n,) int8.
        hessian: ∇∇g = ∂n/∂x (n, 3, 3) [1/mm], symmetric, with ∇∇g·n = 0.
        point: closest point x̄ = x − g n on the surface (n, 3) [mm].
    """

    gap: np.ndarray
    normal: np.ndarray
    zone: np.ndarray
    hessian: np.ndarray
    point: np.ndarray


def _unit(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector, got shape {v.shape}")
    norm = np.linalg.norm(v)
    if not norm > 0.0:
        raise ValueError(f"{name} must be non-zero")
    return v / norm


def _points(x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {x.shape}")
    return x


def _outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[:, :, None] * b[:, None, :]


def penalty_force_and_stiffness(proj: Projection, kappa_area) -> tuple[np.ndarray, np.ndarray]:
    """Penalty normal force on each workpiece particle and its stiffness (seed eqs. 37, 39, 40).

    With the nodal penalty κ_I [N/mm] (``kappa_area``: a penalty per unit area [N/mm³] times the
    contributory area A_I [mm²], eq. 41; scalar or (n,)), the force **on the particle**, pushing
    it out of the tool along the tool's outward normal, is

        f_I = κ_I ⟨−g⟩ n                                          (37, 39)

    and the stiffness returned is its negative derivative with respect to the particle position,
    i.e. the contribution to the tangent of the residual r = f_int − f_ext (positive for a face):

        K_I = −∂f_I/∂x = κ_I H(−g) (n⊗n − ⟨−g⟩ ∇∇g)                (40)

    ⟨·⟩ is the Macaulay bracket and H the Heaviside step (H(0) = 0, a particle exactly on the
    surface carries no force). On the tip cylinder −⟨−g⟩∇∇g = g (1 − a⊗a − n⊗n)/(R + g), so
    K_I = κ_I [R/‖x − x_C‖ n⊗n + g/‖x − x_C‖ (1 − a⊗a)]: eq. (40) of the seed up to its sign
    (the seed writes ∂f/∂x, with g_N = −g) and with the in-plane projector 1 − a⊗a where the
    seed writes 1 — a cylinder has no curvature along its axis a.

    Returns:
        f (n, 3) [N] and K (n, 3, 3) [N/mm].
    """
    g = proj.gap
    kappa = np.broadcast_to(np.asarray(kappa_area, dtype=float), g.shape)
    pen = np.maximum(-g, 0.0)
    active = (g < 0.0).astype(float)
    f = (kappa * pen)[:, None] * proj.normal
    K = (kappa * active)[:, None, None] * (_outer(proj.normal, proj.normal) - pen[:, None, None] * proj.hessian)
    return f, K


class _RigidSurface:
    """What every rigid surface offers once it has a ``closest_point``."""

    def closest_point(self, x) -> Projection:  # pragma: no cover - interface
        raise NotImplementedError

    def signed_distance(self, x) -> np.ndarray:
        """Signed gap g (n,) [mm] of the points x (n, 3): > 0 outside, < 0 inside (eq. 36)."""
        return self.closest_point(x).gap

    def penalty_force_and_stiffness(self, x, kappa_area) -> tuple[np.ndarray, np.ndarray]:
        """Force on the particles f = κ_I⟨−g⟩n [N] and K = −∂f/∂x [N/mm], see the module function."""
        return penalty_force_and_stiffness(self.closest_point(x), kappa_area)


@dataclass(frozen=True)
class RigidPlane(_RigidSurface):
    """Rigid plane through ``point`` [mm] with unit ``normal`` pointing to the side the body stays on.

    g = n·(x − p), as the walls of :mod:`pfemx.effects.contact`; every point has zone 0 and a zero
    Hessian.
    """

    point: tuple[float, float, float]
    normal: tuple[float, float, float]

    def __post_init__(self):
        object.__setattr__(self, "point", tuple(float(v) for v in np.asarray(self.point, dtype=float).reshape(3)))
        object.__setattr__(self, "normal", tuple(float(v) for v in _unit(self.normal, "normal")))

    def closest_point(self, x) -> Projection:
        """Projection of the points x (n, 3) [mm] onto the plane."""
        x = _points(x)
        n = np.asarray(self.normal)
        g = (x - np.asarray(self.point)) @ n
        normal = np.broadcast_to(n, x.shape).copy()
        return Projection(g, normal, np.zeros(len(x), dtype=np.int8), np.zeros((len(x), 3, 3)),
                          x - g[:, None] * normal)


@dataclass(frozen=True)
class CuttingTool(_RigidSurface):
    """Rigid cutter of seed Fig. 3: rake and flank planes joined tangentially by a tip cylinder.

    Attributes:
        radius: tip radius R [mm].
        rake_angle: rake angle γ [deg], positive when the rake face leans back from the cut
            (the chip side of the tool gets sharper); negative rake allowed.
        flank_angle: flank (clearance) angle α [deg] between the flank face and the machined
            surface.
        tip: centre C of the tip circle [mm] (a point of the cylinder's axis; the centre of the
            width of a finite tool).
        cutting_direction: unit vector c, the direction in which the tool moves relative to the
            workpiece (normalised on construction).
        feed_direction: unit vector f ⟂ c from the tool tip through the uncut chip thickness,
            towards the free surface; the profile plane is span(c, f).
        width: tool width w [mm] along the edge, centred on C; ``None`` for an infinite tool.
        inclination: inclination angle λ [deg] of the cutting edge (oblique cutting): the tool
            is turned by λ about f, the normal of the machined surface, so that the edge
            a_λ = cos λ (c × f) + sin λ c is no longer normal to the cutting direction.

    The wedge angle β = 90° − γ − α must lie in (0°, 180°). The tool is infinite along its two
    faces (the seed's "two planes and a tip semi-circle"): only the region around the tip and
    the chip matters.
    """

    radius: float
    rake_angle: float
    flank_angle: float
    tip: tuple[float, float, float] = (0.0, 0.0, 0.0)
    cutting_direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    feed_direction: tuple[float, float, float] = (0.0, 1.0, 0.0)
    width: float | None = None
    inclination: float = 0.0

    def __post_init__(self):
        if not self.radius > 0.0:
            raise ValueError(f"tip radius must be > 0 mm, got {self.radius}")
        beta = 90.0 - self.rake_angle - self.flank_angle
        if not 0.0 < beta < 180.0:
            raise ValueError(f"wedge angle 90° − γ − α = {beta}° must lie in (0°, 180°)")
        if self.width is not None and not self.width > 0.0:
            raise ValueError(f"tool width must be > 0 mm or None, got {self.width}")
        c = _unit(self.cutting_direction, "cutting_direction")
        f = _unit(self.feed_direction, "feed_direction")
        if abs(c @ f) > 1e-9:
            raise ValueError(f"cutting_direction and feed_direction must be orthogonal (c·f = {c @ f:.3g})")
        object.__setattr__(self, "cutting_direction", tuple(float(v) for v in c))
        object.__setattr__(self, "feed_direction", tuple(float(v) for v in f))
        object.__setattr__(self, "tip", tuple(float(v) for v in np.asarray(self.tip, dtype=float).reshape(3)))

    # --- frame --------------------------------------------------------------------------------

    @cached_property
    def frame(self) -> np.ndarray:
        """Rows e₁ = c_λ (profile axis along the cut), e₂ = f, e₃ = a_λ (edge): a right-handed basis."""
        c, f = np.asarray(self.cutting_direction), np.asarray(self.feed_direction)
        a = np.cross(c, f)
        lam = np.radians(self.inclination)
        # rotation by λ about f: f × a = c and f × c = −a
        return np.array([np.cos(lam) * c - np.sin(lam) * a, f, np.cos(lam) * a + np.sin(lam) * c])

    @property
    def edge(self) -> np.ndarray:
        """Unit direction a_λ of the cutting edge (the tip cylinder's axis)."""
        return self.frame[2]

    @property
    def wedge_angle(self) -> float:
        """β = 90° − γ − α [deg]."""
        return 90.0 - self.rake_angle - self.flank_angle

    @cached_property
    def _profile_vectors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        g, a = np.radians(self.rake_angle), np.radians(self.flank_angle)
        n_r, t_r = np.array([np.cos(g), np.sin(g)]), np.array([-np.sin(g), np.cos(g)])
        n_f, t_f = np.array([-np.sin(a), -np.cos(a)]), np.array([-np.cos(a), np.sin(a)])
        return n_r, t_r, n_f, t_f

    @property
    def rake_normal(self) -> np.ndarray:
        """Outward unit normal of the rake face in 3D."""
        return self._profile_vectors[0] @ self.frame[:2]

    @property
    def flank_normal(self) -> np.ndarray:
        """Outward unit normal of the flank face in 3D."""
        return self._profile_vectors[2] @ self.frame[:2]

    # --- projection ---------------------------------------------------------------------------

    def _profile(self, y: np.ndarray):
        """2D signed distance of the profile at local points y (n, 2), seed §3.2–3.3.

        The seed's zones (Fig. 4) are the normal cones of the wedge: a point lies in the tip zone
        iff it is behind both faces' tangents, y·t_r < 0 and y·t_f < 0; there the closest point is
        on the circle and g = ‖y‖ − R, n = y/‖y‖ (the seed's rule (2), the segment from the tool
        centre to the particle). Everywhere else the closest face is the one with the larger
        plane distance, g = max(n_r·y, n_f·y) − R (rule (1) and "the surface with the minimum
        gap" — the same choice for the signed distance of a convex wedge), exact outside and
        inside.

        Returns g (n,), local normal (n, 2), zone (n,), local Hessian (n, 2, 2).
        """
        n_r, t_r, n_f, t_f = self._profile_vectors
        R = self.radius
        s_r, s_f = y @ n_r, y @ n_f
        tip = (y @ t_r < 0.0) & (y @ t_f < 0.0)
        rho = np.hypot(y[:, 0], y[:, 1])
        # at the tip centre itself the normal is undefined: take the bisector of the tip sector
        bis = (n_r + n_f) / np.linalg.norm(n_r + n_f)
        safe = np.maximum(rho, 1e-12 * R)
        m_tip = np.where((rho > 1e-12 * R)[:, None], y / safe[:, None], bis)
        rake = s_r >= s_f
        g = np.where(tip, rho, np.maximum(s_r, s_f)) - R
        m = np.where(tip[:, None], m_tip, np.where(rake[:, None], n_r, n_f))
        zone = np.where(tip, Zone.TIP, np.where(rake, Zone.RAKE, Zone.FLANK)).astype(np.int8)
        # curvature of the circle: ∂(y/ρ)/∂y = (1 − m⊗m)/ρ, ρ = R + g; flat faces: 0
        H = np.where(tip[:, None, None], (np.eye(2) - _outer(m, m)) / safe[:, None, None], 0.0)
        return g, m, zone, H

    def closest_point(self, x) -> Projection:
        """Closest-point projection of the points x (n, 3) [mm] onto the tool surface (eq. 36).

        Without width the tool is a prism along a_λ and g is the profile's 2D signed distance g₂.
        With width, d_z = |z| − w/2 (z = a_λ·(x − C)) and, as for any extrusion,

            g = max(g₂, d_z)            if g₂ ≤ 0 or d_z ≤ 0   (profile face or side face)
            g = √(g₂² + d_z²)           if g₂ > 0 and d_z > 0  (edge of a side face)

        with n = (g₂ n₂ + d_z sign(z) a_λ)/g and ∇∇g = (n₂⊗n₂ + a_λ⊗a_λ − n⊗n + g₂ ∇∇g₂)/g on
        the edges (zone 3, like the side faces, whose Hessian is 0).
        """
        x = _points(x)
        E = self.frame
        y = (x - np.asarray(self.tip)) @ E.T
        g2, m2, zone, H2l = self._profile(y[:, :2])
        n2 = m2 @ E[:2]
        H2 = np.einsum("ai,nab,bj->nij", E[:2], H2l, E[:2])
        if self.width is None:
            g, n, H = g2, n2, H2
        else:
            z = y[:, 2]
            na = np.where(z >= 0.0, 1.0, -1.0)[:, None] * E[2]
            dz = np.abs(z) - 0.5 * self.width
            edge = (g2 > 0.0) & (dz > 0.0)
            side = (dz > g2) & ~edge
            psi = np.where(edge, np.hypot(g2, dz), 1.0)
            ne = (g2[:, None] * n2 + dz[:, None] * na) / psi[:, None]
            He = (_outer(n2, n2) + np.outer(E[2], E[2]) - _outer(ne, ne) + g2[:, None, None] * H2) / psi[:, None, None]
            g = np.where(edge, psi, np.maximum(g2, dz))
            n = np.where(edge[:, None], ne, np.where(side[:, None], na, n2))
            H = np.where(edge[:, None, None], He, np.where(side[:, None, None], 0.0, H2))
            zone = np.where(edge | side, Zone.SIDE, zone).astype(np.int8)
        return Projection(g, n, zone, H, x - g[:, None] * n)


def contributory_area(x, faces) -> np.ndarray:
    """Contributory (nodal) area A_I [mm²] of eq. (41): a third of each adjacent boundary triangle.

    Args:
        x: particle positions (n, 3) [mm].
        faces: boundary triangles (m, 3), indices into x.

    Returns:
        A (n,) [mm²], zero for particles on no face; Σ A_I is the area of the surface.
    """
    x = _points(x)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    p = x[faces]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    return np.bincount(faces.ravel(), weights=np.repeat(area / 3.0, 3), minlength=len(x))


def default_penalty(E: float, areas, factor: float = 1000.0, length: float | None = None,
                    a_min: float | None = None) -> np.ndarray:
    """Nodal penalty κ_I [N/mm] proportional to the contributory area (seed eq. 41).

    The seed (eq. 41) asks for κ_I ≥ E and gives as a usual value

        κ_I ≥ 1000 E (A_I / A_min)

    with A_I the contributory area of the contact particle and A_min the smallest contributory
    area of a contact node; κ_I ∝ A_I is what lets the penalty pass the patch test (a uniform
    pressure gives a uniform penetration). Read literally, E·A_I/A_min is a stress [N/mm²], not
    a nodal spring [N/mm]: a length ℓ is implicit (1 in the seed's units). Here

        κ_I = factor · E · (A_I / A_min) · ℓ,    ℓ = √A_min by default,

    so a pressure p gives the same penetration δ = p A_I/κ_I = p A_min/(factor E ℓ) at every
    contact particle; with ℓ = √A_min (≈ 0.93 h on a regular surface mesh of edge h)
    δ/ℓ = p/(factor·E), a mesh-independent relative penetration — the rule of
    :mod:`pfemx.effects.contact` (κ = factor·E/h_min per unit area) with h_min → √A_min.
    ``length=1.0`` reproduces the seed's formula in mm literally.

    Args:
        E: Young's modulus [MPa].
        areas: contributory areas A_I (n,) [mm²] (:func:`contributory_area`); 0 = not a contact node.
        factor: the seed's 1000.
        length: ℓ [mm]; ``None`` for √A_min.
        a_min: A_min [mm²]; ``None`` for the smallest positive entry of ``areas`` (pass the global
            minimum when the particles are distributed over MPI ranks).

    Returns:
        κ_I (n,) [N/mm].
    """
    areas = np.asarray(areas, dtype=float)
    if a_min is None:
        positive = areas[areas > 0.0]
        if positive.size == 0:
            return np.zeros_like(areas)
        a_min = float(positive.min())
    if not a_min > 0.0:
        raise ValueError(f"A_min must be > 0 mm², got {a_min}")
    ell = np.sqrt(a_min) if length is None else float(length)
    return factor * E * (areas / a_min) * ell
