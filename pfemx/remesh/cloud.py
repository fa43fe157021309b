"""The particle cloud: positions, tetrahedra (or triangles), nodal fields and cell (Gauss-point) history."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Cloud"]


@dataclass
class Cloud:
    """Particles and their tessellation (P1 tetrahedra: one Gauss point of history per cell).

    ``x`` (n, 3) positions [mm]; ``cells`` (c, 4) particle indices, positively oriented (a 2D
    body: x[:, 2] = 0 and ``cells`` (c, 3) counter-clockwise triangles, nodal vectors (n, 2));
    ``nodal`` name → (n, k) values carried by the particles (displacement, velocity, p/φ, θ …);
    ``cell_data`` name → (c, k) history (bᵉ, J, ēᵖ …); ``ids`` (n,) persistent particle
    identifiers (new particles get fresh ones); ``fixed`` (n,) particles that must survive
    (boundary particles, probes).
    """

    x: np.ndarray
    cells: np.ndarray
    nodal: dict[str, np.ndarray] = field(default_factory=dict)
    cell_data: dict[str, np.ndarray] = field(default_factory=dict)
    ids: np.ndarray | None = None
    fixed: np.ndarray | None = None

    def __post_init__(self):
        self.x = np.asarray(self.x, dtype=float)
        self.cells = np.asarray(self.cells, dtype=np.int64)
        if self.ids is None:
            self.ids = np.arange(len(self.x), dtype=np.int64)
        if self.fixed is None:
            self.fixed = np.zeros(len(self.x), dtype=bool)

    def renumbering(self, which) -> np.ndarray:
        """(n,) the new index of each particle in :meth:`take` of ``which``, −1 where it is dropped:
        maps other connectivity (boundary faces) the way ``take`` maps the cells."""
        ren = np.full(len(self.x), -1, dtype=np.int64)
        index = np.flatnonzero(which) if np.asarray(which).dtype == bool else np.asarray(which, dtype=np.int64)
        ren[index] = np.arange(len(index))
        return ren

    def take(self, which) -> Cloud:
        """The particles ``which`` (a boolean mask over the particles, or distinct indices in
        their new order) with their nodal values, ids and fixed flags. A cell all of whose
        particles are taken is kept, renumbered (see :meth:`renumbering`), with its cell
        history; a cell that loses a particle is dropped with its history."""
        which = np.asarray(which)
        ren = self.renumbering(which)
        cells = ren[self.cells]
        whole = np.all(cells >= 0, axis=1)
        return Cloud(self.x[which], cells[whole], {k: v[which] for k, v in self.nodal.items()},
                     {k: v[whole] for k, v in self.cell_data.items()}, self.ids[which], self.fixed[which])

    def append(self, x, nodal: dict[str, np.ndarray] | None = None, fixed=None, first_id: int | None = None) -> Cloud:
        """This cloud with the particles ``x`` (m, 3) added after its own: ``nodal`` gives their
        values of every nodal field (the same names as the cloud's), ``fixed`` their flags (none
        by default); they get the fresh ids ``first_id``, ``first_id + 1`` … (default: one past
        the largest id). The cells and their history are kept: the new particles are in none."""
        x = np.asarray(x, dtype=float).reshape(-1, 3)
        nodal = {} if nodal is None else nodal
        if set(nodal) != set(self.nodal):
            raise ValueError(f"append: nodal fields {sorted(nodal)} differ from the cloud's {sorted(self.nodal)}")
        first = int(self.ids.max(initial=-1)) + 1 if first_id is None else int(first_id)
        fixed = np.zeros(len(x), dtype=bool) if fixed is None else np.asarray(fixed, dtype=bool)
        return Cloud(np.vstack([self.x, x]), self.cells,
                     {k: np.concatenate([v, nodal[k]]) for k, v in self.nodal.items()}, dict(self.cell_data),
                     np.concatenate([self.ids, first + np.arange(len(x), dtype=np.int64)]),
                     np.concatenate([self.fixed, fixed]))

    @property
    def n_particles(self) -> int:
        """Number of particles."""
        return len(self.x)

    @property
    def n_cells(self) -> int:
        """Number of tetrahedra (triangles of a 2D body)."""
        return len(self.cells)
