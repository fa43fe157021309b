"""The effect protocol: what the driver asks of every physical effect, and the registry.

A scene declares its physics; :func:`declared` returns, in build order, the classes of the
effects it calls for, and the model (:class:`pfemx.model.Model`) builds one of each on a mesh and
asks them, in that order, for everything else. The driver never names an effect.

One mesh's life: ``Effect(mech, model)`` creates the fields; :meth:`Effect.couple` is called once
every declared effect exists (an effect finds another through ``model.find``); the mechanical
residual is the sum of the effects' :meth:`Effect.residual` terms, and its Jacobian is
``ufl.derivative`` of that sum. One step (seed §2.1, Box 1):

1. :meth:`Effect.begin_step` — prescribed values at the end of the step (t_new, Δt), and
   :meth:`Effect.predictor` — a guess of Δu;
2. :meth:`Effect.iterate` — before every assembly (return map, contact kernels);
3. after convergence :meth:`Effect.judge` — a step too large for accuracy is cut back —, then
   :meth:`Effect.reactions` — forces of its conditions on named regions — and
   :meth:`Effect.converged` — measures of the converged iterate (forces),
   then :meth:`Effect.commit` — history at the converged iterate, before the particles move;
4. the mechanics moves the particles, then :meth:`Effect.after_move` — what lives on the
   configuration reached (the heat equation of the isothermal split);
5. :meth:`Effect.measure` — history columns of the committed state.

When the step control has no cutback left, :meth:`Effect.limit` tells whether the structure has
reached a limit load (the run then ends "limit reached" rather than "failed"), with the history
columns of :meth:`Effect.load_columns` as the loads there.

A PFEM regeneration or a restart rebuilds every effect on the new mesh: :meth:`Effect.state`
and :meth:`Effect.load` carry the per-particle and per-cell arrays, :meth:`Effect.memo` and
:meth:`Effect.restore` the few scalars (times, accumulated sums) as a JSON-able dict.

Adding an effect: a module with a subclass of :class:`Effect` and one line in :data:`REGISTRY`
(docs/effects.md has a worked example).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

__all__ = ["REGISTRY", "Effect", "declared", "register"]


class Effect:
    """Base class of an effect: every hook has a no-op default, so an effect writes only its own."""

    #: unique key of the effect (``model.find(key)``, the memo of a checkpoint)
    key: ClassVar[str] = ""
    #: its name in ``scene.effects`` when that differs from ``key`` (walls and tools: "contact")
    scene_name: ClassVar[str | None] = None
    #: wall-time phase this effect books its :meth:`after_move` under (summary "wall_time_phases"), or None
    phase: ClassVar[str | None] = None
    #: history columns of the committed state, in order (an effect may instead override :meth:`columns`)
    column_names: ClassVar[tuple[str, ...]] = ()

    def __init__(self, mech, model):
        self.mech, self.model = mech, model

    # ---------------------------------------------------------------- declaration
    @staticmethod
    def declared(scene) -> bool:
        """True when ``scene`` calls for this effect."""
        return False

    def columns(self) -> list[str]:
        """History columns this effect writes (after the mechanics' own)."""
        return list(self.column_names)

    # ---------------------------------------------------------------- build
    def couple(self) -> None:
        """Called once every declared effect exists on this mesh: find the others (``model.find``)."""

    def residual(self):
        """UFL term added to the mechanical residual (residual sign), or None."""
        return

    #: compiled forms this effect adds (reported in summary.json "forms")
    forms: tuple[str, ...] = ()
    #: (κ constant, κ [N/mm³]) pairs a penalty continuation scales (contact effects)
    penalties: ClassVar[tuple] = ()

    # ---------------------------------------------------------------- step
    def begin_step(self, t_new: float, dt: float) -> None:
        """Set what is prescribed at the end of the step (t_new [s], Δt [s])."""

    def predictor(self, dt: float) -> np.ndarray | None:
        """A guess of the step's Δu (Vu-ordered array) this effect knows better than the mechanics
        (e.g. Newmark's constant acceleration), or None."""
        return None

    def iterate(self) -> None:
        """Hook before every assembly of the step's Newton iterations."""

    def judge(self, dt: float) -> str | None:
        """After convergence: why the step is too large for this effect's accuracy (a cutback), or None."""
        return None

    def converged(self) -> dict[str, float]:
        """Measures of the converged iterate, before anything is committed (e.g. contact forces)."""
        return {}

    def reactions(self) -> dict[str, np.ndarray]:
        """Force [N], shape (3,), that this effect's conditions exert on the body over each region
        named in ``output.reactions``, at the converged iterate: added to that region's
        ``R_<region>_*`` (a surface load's applied resultant)."""
        return {}

    def augment(self) -> bool:
        """After a converged Newton solve: update this effect's multipliers (an augmented-Lagrangian
        contact whose penetration exceeds its bound) and return True to have the step solved again."""
        return False

    def commit(self, dt: float) -> None:
        """Accept the step at the converged iterate, before the particles move."""

    def after_move(self, t_new: float, dt: float) -> float:
        """Work on the configuration just reached; returns wall time to book as this effect's phase [s]."""
        return 0.0

    def measure(self) -> dict[str, float]:
        """History values of the committed state (all ranks)."""
        return {}

    def load_columns(self) -> list[str]:
        """The history columns of this effect that hold prescribed loads or their resultants."""
        return []

    def limit(self) -> dict | None:
        """After the run ran out of cutbacks: the evidence (JSON-able) that the structure has reached
        a limit load on this effect's load path, or None (then the run failed)."""
        return None

    def obstacles(self) -> tuple:
        """Rigid bodies at their current place that a regeneration's new particles must avoid."""
        return ()

    def heat_sources(self) -> list[tuple]:
        """(flux into the body [N/(mm·s)] as a P1 function, facet group) pairs for the heat equation."""
        return []

    def penetration(self) -> float | None:
        """Largest penetration of a particle into an obstacle of this effect [mm], or None."""
        return None

    # ---------------------------------------------------------------- output
    def point_data(self) -> dict[str, np.ndarray]:
        """Arrays at the geometry nodes written with the fields."""
        return {}

    def cell_data(self) -> dict[str, np.ndarray]:
        """Arrays per local cell written with the fields."""
        return {}

    #: names of the nodal fields this effect adds (summary.json "fields")
    fields: tuple[str, ...] = ()
    #: names of the history fields this effect adds (summary.json "history_fields")
    history_fields: tuple[str, ...] = ()

    # ---------------------------------------------------------------- state
    def state(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """(nodal, cell) arrays that define this effect's converged state on this mesh."""
        return {}, {}

    def load(self, nodal: dict[str, np.ndarray], cells: dict[str, np.ndarray]) -> None:
        """Set :meth:`state`-shaped arrays on a new mesh."""

    def memo(self) -> dict:
        """Scalars that outlive a mesh (JSON-able): times, accumulated sums."""
        return {}

    def restore(self, memo: dict) -> None:
        """Take :meth:`memo` of the same effect on the previous mesh (or from a checkpoint)."""

    def regenerated(self) -> None:
        """After a regeneration changed the mesh and every state was loaded and restored."""

    def summary(self) -> dict:
        """Entries of summary.json."""
        return {}

    def destroy(self) -> None:
        """Free PETSc objects of this mesh."""


#: the effects pfemx knows, in build order (an effect may find only those before it at build time,
#: all of them in :meth:`Effect.couple`)
REGISTRY: list[type[Effect]] = []


def register(cls: type[Effect], *, before: type[Effect] | None = None) -> type[Effect]:
    """Add an effect class to :data:`REGISTRY` (at the end, or before ``before``); usable as a decorator."""
    if cls in REGISTRY:
        return cls
    REGISTRY.insert(REGISTRY.index(before) if before is not None else len(REGISTRY), cls)
    return cls


def declared(scene) -> list[type[Effect]]:
    """Classes of the effects ``scene`` declares, in build order."""
    return [cls for cls in REGISTRY if cls.declared(scene)]
