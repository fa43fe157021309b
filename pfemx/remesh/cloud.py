"""The particle cloud: positions, tetrahedra, nodal fields and cell (Gauss-point) history."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Cloud"]


@dataclass
class Cloud:
    """Particles and their tessellation (P1 tetrahedra: one Gauss point of history per cell).

    ``x`` (n, 3) positions [mm]; ``cells`` (c, 4) particle indices, positively oriented;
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

    @property
    def n_particles(self) -> int:
        """Number of particles."""
        return len(self.x)

    @property
    def n_cells(self) -> int:
        """Number of tetrahedra."""
        return len(self.cells)
