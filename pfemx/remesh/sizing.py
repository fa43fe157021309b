"""A size field h(x) [mm] for the regeneration: small elements at the cutting edge and where the
material dissipates plastically (the primary and secondary shear zones), large far away.

At each particle i (positions x [mm], the cells and their last-step plastic work w_e [MPa])

    h⁰_i = min(h_edge + s ⟨d_i − b⟩,  h_zone if max_{e ∋ i} w_e > w_zone,  h_far)
    h_i  = clip(h⁰_i, h_lo, h_far),        h_lo = min(h_edge, h_zone)

with d_i the distance to the nearest cutting edge (the tip cylinder of a
:class:`~pfemx.tools.geometry.CuttingTool`, 0 on and inside it), s the growth of h per mm of
distance [-] and b [mm] the width of the band around the edge where h stays h_edge (0: none).
Then the grading is limited over the mesh edges (a Lipschitz bound),

    h_i ≤ h_j + (γ − 1) |x_i − x_j|        for every edge ij,

the smallest field below h satisfying it: the shortest path from a virtual source joined to every
particle j by an edge of weight h_j, the mesh edges weighing (γ − 1)|x_i − x_j| (Dijkstra). Two
neighbours an edge L apart then differ in size by a factor of at most 1 + (γ − 1) L / h_j, γ where
the mesh follows the field (L ≈ h).

With ``profile`` every length is measured in the profile plane of the tool (the component along
its cutting edge a left out, |(1 − a⊗a)(x_i − x_j)|): a plane-strain slab one element thick is
refined in its plane only, not across its width.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .quality import cell_edges, unique_rows

__all__ = ["SizeField", "edge_distance", "grading_limit", "long_surface_edges", "mesh_edges", "metric", "nodal_max",
           "size_at_particles", "size_insertion_points", "splittable_edges"]


@dataclass(frozen=True)
class SizeField:
    """The parameters of the size field (lengths in mm).

    ``edge``: h at the cutting edge (None: no edge criterion); ``far``: h far away (the upper
    bound); ``slope``: growth of h per mm of distance from the edge [-]; ``grading``: γ of the
    Lipschitz bound, the largest ratio of neighbouring sizes [-]; ``zone``: h where the last
    step's plastic work per unit volume exceeds ``work`` [MPa] (None: no zone criterion);
    ``profile``: lengths measured in the tools' profile plane; ``band``: the distance from the
    edge [mm] within which h stays ``edge`` (it grows by ``slope`` beyond).
    """

    edge: float | None
    far: float
    slope: float = 0.5
    grading: float = 1.5
    zone: float | None = None
    work: float | None = None
    profile: bool = False
    band: float = 0.0

    @property
    def lower(self) -> float:
        """h_lo = min(h_edge, h_zone) [mm] (of those given; h_far with neither): the field's lower bound."""
        zone = self.zone if self.work is not None else None
        return min([v for v in (self.edge, zone) if v is not None], default=self.far)


def _edged(obstacles) -> list:
    """The obstacles that have a cutting edge (a tip cylinder: ``tip``, ``edge``, ``radius``)."""
    return [o for o in obstacles if all(hasattr(o, k) for k in ("tip", "edge", "radius"))]


def edge_distance(x: np.ndarray, obstacles) -> np.ndarray:
    """(n,) distance [mm] of the points x (n, 3) to the nearest cutting edge.

    The edge is the tip cylinder (centre line C + t a, radius R) of each obstacle that has one,

        d = √(⟨‖(1 − a⊗a)(x − C)‖ − R⟩² + ⟨|a·(x − C)| − w/2⟩²)

    (the second term only for a tool of finite width w); 0 on and inside the cylinder, ∞ without
    such an obstacle (walls have no edge)."""
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    d = np.full(len(x), np.inf)
    for o in _edged(obstacles):
        a, r = np.asarray(o.edge, dtype=float), x - np.asarray(o.tip, dtype=float)
        along = r @ a
        radial = np.maximum(np.linalg.norm(r - along[:, None] * a, axis=1) - o.radius, 0.0)
        width = getattr(o, "width", None)
        beyond = np.maximum(np.abs(along) - 0.5 * width, 0.0) if width is not None else 0.0
        d = np.minimum(d, np.hypot(radial, beyond))
    return d


def metric(obstacles, profile: bool) -> np.ndarray:
    """(3, 3) the projector lengths are measured with: 1 − a⊗a (a the first cutting edge) with
    ``profile``, else the identity."""
    edged = _edged(obstacles)
    if not (profile and edged):
        return np.eye(3)
    a = np.asarray(edged[0].edge, dtype=float)
    return np.eye(3) - np.outer(a, a)


def mesh_edges(cells: np.ndarray) -> np.ndarray:
    """(m, 2) the distinct edges of the tetrahedra (or triangles), sorted vertex pairs."""
    return unique_rows(np.sort(cells[:, cell_edges(cells)].reshape(-1, 2), axis=1))


def nodal_max(cells: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """(n,) the largest cell value around each particle (−∞ for a particle in no cell)."""
    out = np.full(n, -np.inf)
    np.maximum.at(out, cells.ravel(), np.repeat(values, cells.shape[1]))
    return out


def grading_limit(x: np.ndarray, edges: np.ndarray, h: np.ndarray, grading: float,
                  P: np.ndarray | None = None) -> np.ndarray:
    """The largest field ≤ h [mm] with h_i ≤ h_j + (γ − 1)|P(x_i − x_j)| on every edge ij
    (``grading`` γ > 1): min over j of h_j + (γ − 1) × the graph distance from i to j, by
    Dijkstra from a virtual source joined to each particle j by an edge of weight h_j."""
    n = len(h)
    if len(edges) == 0:
        return np.asarray(h, dtype=float).copy()
    P = np.eye(3) if P is None else P
    L = np.linalg.norm((x[edges[:, 1]] - x[edges[:, 0]]) @ P.T, axis=1)
    w = np.maximum((grading - 1.0) * L, 1e-300)  # (a zero weight reads as no edge)
    src = np.full(n, n)
    rows = np.concatenate([edges[:, 0], edges[:, 1], src])
    cols = np.concatenate([edges[:, 1], edges[:, 0], np.arange(n)])
    G = coo_matrix((np.concatenate([w, w, h]), (rows, cols)), shape=(n + 1, n + 1)).tocsr()
    return np.minimum(dijkstra(G, directed=True, indices=n)[:n], h)


def size_at_particles(x: np.ndarray, cells: np.ndarray, cell_data: dict, obstacles, spec: SizeField) -> np.ndarray:
    """(n,) the size field h [mm] at the particles (module docstring), the work criterion on the
    cell field ``"work"`` (plastic work of the last step per unit volume [MPa]) when present."""
    n = len(x)
    h = np.full(n, float(spec.far))
    if spec.edge is not None:
        d = edge_distance(x, obstacles)
        if spec.band > 0.0:
            d = np.maximum(d - spec.band, 0.0)
        h = np.minimum(h, spec.edge + spec.slope * d)
    if spec.zone is not None and spec.work is not None and "work" in cell_data and len(cells):
        w = np.asarray(cell_data["work"]).reshape(len(cells), -1)[:, 0]
        h = np.where(nodal_max(cells, w, n) > spec.work, np.minimum(h, spec.zone), h)
    h = np.clip(h, spec.lower, spec.far)
    return grading_limit(x, mesh_edges(cells), h, spec.grading, metric(obstacles, spec.profile))


def splittable_edges(cells: np.ndarray, faces: np.ndarray, n: int) -> np.ndarray:
    """(c, 6) True for the cell edges that are not edges of a boundary face: their midpoints lie
    inside the body, and splitting them leaves the surface triangulation as it is. For triangles
    (c, 3) and boundary edges ``faces`` (m, 2): the edges that are not boundary edges."""
    key = np.sort(cells[:, cell_edges(cells)], axis=2)
    key = key[..., 0] * n + key[..., 1]
    fe = np.sort(faces if faces.shape[1] == 2 else faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    return ~np.isin(key, fe[:, 0] * n + fe[:, 1])


def _lengths(v: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lengths |P v| of the edge vectors v (…, 3) [mm], and which edges leave the profile
    plane, |(1 − P) v| > 0.1 |P v| (more than 5.7°; none for P = 1): those are never split, so a
    plane-strain slab is refined on its two faces only and gets no particles inside its width."""
    L = np.linalg.norm(v @ P.T, axis=-1)
    return L, np.linalg.norm(v - v @ P.T, axis=-1) > 0.1 * L


def size_insertion_points(x: np.ndarray, cells: np.ndarray, h: np.ndarray, splittable: np.ndarray,
                          P: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Insertion by the size field: each element with a splittable edge longer than the field at
    its midpoint, |P(x_b − x_a)| > ½(h_a + h_b), gets a particle at the midpoint of the edge
    where that ratio is largest (the seed's "middle of the largest edge", largest relative to
    h); deduplicated. With a profile projector P, only edges in the profile plane are split
    (:func:`_lengths`). Returns the points (m, 3) and (m,) a cell holding each one's edge."""
    P = np.eye(3) if P is None else P
    E = cell_edges(cells)
    a, b = cells[:, E[:, 0]], cells[:, E[:, 1]]
    L, across = _lengths(x[b] - x[a], P)
    ratio = np.where(splittable & ~across, L / (0.5 * (h[a] + h[b])), 0.0)
    which = np.flatnonzero(ratio.max(axis=1) > 1.0)
    if len(which) == 0:
        return np.empty((0, 3)), np.empty(0, dtype=np.int64)
    k = np.argmax(ratio[which], axis=1)
    e = np.sort(np.column_stack([a[which, k], b[which, k]]), axis=1)
    e, inv = unique_rows(e, return_inverse=True)
    parent = np.empty(len(e), dtype=np.int64)
    parent[inv] = which
    return 0.5 * (x[e[:, 0]] + x[e[:, 1]]), parent


def long_surface_edges(x: np.ndarray, faces: np.ndarray, h: np.ndarray, P: np.ndarray | None = None) -> np.ndarray:
    """(k, 2) the surface edges longer than the field at their midpoint, |P(x_b − x_a)| > ½(h_a + h_b)
    (sorted vertex pairs): the boundary refinement's edges under the size field (of a 2D body's
    boundary edges ``faces`` (m, 2) too)."""
    from .boundary import surface_edges

    P = np.eye(3) if P is None else P
    e = unique_rows(np.sort(faces, axis=1)) if faces.shape[1] == 2 else surface_edges(faces).edges
    L, across = _lengths(x[e[:, 1]] - x[e[:, 0]], P)
    return e[(L > 0.5 * (h[e[:, 0]] + h[e[:, 1]])) & ~across]
