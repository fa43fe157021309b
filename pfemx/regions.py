"""Named regions of a scene → boundary facets of the current mesh (PFEM: re-located each remesh).

A geometric selector (plane, box, cylinder, sphere, all) takes the boundary facets whose every
vertex passes its test; the outward-normal filter and the combinations (``all_of``, ``any_of``,
``none_of``) then act on those facet sets. Each rank selects among its own facets; only the
counts are summed over the ranks. Lengths in mm, angles in degrees.
"""

from __future__ import annotations

import numpy as np

from ._dolfinx import MPI, mesh
from .geometry import Body
from .scene import SceneError
from .scene.schema import AXES, Region

__all__ = ["BoundaryTags", "locate_region_facets", "locate_regions", "node_to_vertex", "outward_normals",
           "region_counts", "region_marker", "tag_facets"]


class BoundaryTags:
    """One facet meshtags for every boundary integral of a mesh (DOLFINx wants a single one per
    integral type in a form), with overlapping groups allowed.

    Effects ``request`` facet groups while they are built; each facet is tagged by the set of
    groups it belongs to, and ``measure(group)`` integrates over every tag whose set contains the
    group. Call ``measure`` only after all requests (the tags are frozen at the first call).
    ``radial``: an axisymmetric body (x = r), whose boundary integrals carry 2π r
    (:class:`pfemx.forms.kinematics.Weighted`: forces over the whole circumference).
    """

    def __init__(self, m: mesh.Mesh, radial: bool = False):
        self.mesh, self.groups, self._ds, self._ids = m, [], None, None
        self.radial = radial

    def request(self, facets: np.ndarray) -> int:
        """Register a facet group; returns its group number."""
        if self._ds is not None:
            raise RuntimeError("BoundaryTags: all groups must be requested before the first measure")
        self.groups.append(np.asarray(facets, dtype=np.int32))
        return len(self.groups) - 1

    def _freeze(self):
        import ufl

        n = len(self.groups)
        if n > 62:
            raise ValueError(f"at most 62 boundary groups per mesh, got {n}")
        facets = np.concatenate(self.groups) if n else np.empty(0, np.int32)
        bits = np.concatenate([np.full(len(f), 1 << g, dtype=np.int64) for g, f in enumerate(self.groups)]) \
            if n else np.empty(0, np.int64)
        uf, inv = np.unique(facets, return_inverse=True)
        mask = np.zeros(len(uf), dtype=np.int64)
        np.bitwise_or.at(mask, inv, bits)
        # a tag per distinct set of groups, numbered the same on every rank (from the bit masks)
        comm = self.mesh.comm
        masks = np.array(sorted(set().union(*comm.allgather(set(np.unique(mask).tolist())))), dtype=np.int64)
        tags = (np.searchsorted(masks, mask) + 1).astype(np.int32)
        mt = mesh.meshtags(self.mesh, self.mesh.topology.dim - 1, uf.astype(np.int32), tags)
        self._ds = ufl.Measure("ds", domain=self.mesh, subdomain_data=mt)
        self._ids = [tuple(int(i + 1) for i in np.flatnonzero((masks >> g) & 1)) for g in range(n)]

    def measure(self, group: int, metadata: dict):
        """``ds`` restricted to a group, with the given quadrature metadata."""
        if self._ds is None:
            self._freeze()
        ids = self._ids[group]
        ds = self._ds(ids if ids else (-1,), metadata=metadata)
        if self.radial:
            import ufl

            from .forms.kinematics import Weighted
            return Weighted(ds, ufl.SpatialCoordinate(self.mesh)[0])
        return ds


def tag_facets(m: mesh.Mesh, groups: list[tuple[np.ndarray, int]]) -> mesh.MeshTags:
    """Facet meshtags from ``(facets, tag)`` groups; a facet in two groups keeps the first tag."""
    fdim = m.topology.dim - 1
    if groups:
        f_all = np.concatenate([f for f, _ in groups])
        t_all = np.concatenate([np.full(len(f), t, dtype=np.int32) for f, t in groups])
    else:
        f_all, t_all = np.empty(0, np.int32), np.empty(0, np.int32)
    order = np.argsort(f_all, kind="stable")
    uf, first = np.unique(f_all[order], return_index=True)
    return mesh.meshtags(m, fdim, uf.astype(np.int32), t_all[order][first])


def region_marker(r: Region):
    """A vectorized marker ``x (3, n) -> bool (n)`` selecting the region's points (x in mm)."""
    if r.kind == "plane":
        ax, val = AXES[r.axis], r.value
        return lambda x: np.abs(x[ax] - val) <= r.tol
    if r.kind == "box":
        lo, hi = np.asarray(r.lower)[:, None] - r.tol, np.asarray(r.upper)[:, None] + r.tol
        return lambda x: np.all((x >= lo) & (x <= hi), axis=0)
    if r.kind == "cylinder":
        p, keep = np.asarray(r.point)[:, None], [i for i in range(3) if i != AXES[r.axis]]
        # distance from the axis: the offset from its point without the axial component
        return lambda x: np.abs(np.linalg.norm((x - p)[keep], axis=0) - r.radius) <= r.tol
    if r.kind == "sphere":
        c = np.asarray(r.centre)[:, None]
        return lambda x: np.abs(np.linalg.norm(x - c, axis=0) - r.radius) <= r.tol
    if r.kind == "point":
        p = np.asarray(r.point)[:, None]
        return lambda x: np.linalg.norm(x - p, axis=0) <= r.tol
    if r.kind in ("all", "normal", "combination"):  # the filters and combinations narrow the boundary
        return lambda x: np.ones(x.shape[1], dtype=bool)
    raise ValueError(f"region '{r.name}' of kind '{r.kind}' has no geometric marker")


def outward_normals(m: mesh.Mesh, facets: np.ndarray) -> np.ndarray:
    """(n, 3) outward unit normals of exterior facets of a P1 tetrahedral (facets: triangles) or
    triangular (facets: edges in z = 0; normals with n_z = 0) mesh.

    A facet's normal is the cross product of two of its edges (in 2D: of its edge and e_z), turned
    away from the centroid of the one cell it bounds (its vertex order says nothing about the outside).
    """
    tdim = m.topology.dim
    m.topology.create_connectivity(tdim - 1, tdim)
    f2c = m.topology.connectivity(tdim - 1, tdim)
    x = m.geometry.x
    facets = np.asarray(facets, dtype=np.int32)
    p = x[mesh.entities_to_geometry(m, tdim - 1, facets)]  # (n, 3 vertices, 3)
    cells = f2c.array[f2c.offsets[facets]]
    inside = x[m.geometry.dofmaps[0][cells]].mean(axis=1) - p.mean(axis=1)
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0] if tdim == 3 else np.array([0.0, 0.0, 1.0]))
    n *= -np.sign(np.einsum("ij,ij->i", n, inside))[:, None]
    return n / np.linalg.norm(n, axis=1)[:, None]


def node_to_vertex(m: mesh.Mesh) -> np.ndarray:
    """(local geometry nodes,) topology vertex of each node (P1 geometry: one vertex per node)."""
    tdim = m.topology.dim
    m.topology.create_connectivity(tdim, 0)
    c2v = m.topology.connectivity(tdim, 0).array.reshape(-1, tdim + 1)
    g = m.geometry.dofmaps[0]
    n2v = np.full(m.geometry.x.shape[0], -1, dtype=np.int32)
    n2v[g.ravel()] = c2v[: len(g)].ravel()
    return n2v


def _facets_of_nodes(m: mesh.Mesh, flags: np.ndarray) -> np.ndarray:
    """Exterior facets whose every node is flagged (regions carried by particles)."""
    fdim = m.topology.dim - 1
    m.topology.create_connectivity(fdim, 0)
    exterior = mesh.exterior_facet_indices(m.topology)
    n2v = node_to_vertex(m)
    vflag = np.zeros(m.topology.index_map(0).size_local + m.topology.index_map(0).num_ghosts, dtype=bool)
    vflag[n2v[flags]] = True
    f2v = m.topology.connectivity(fdim, 0).array.reshape(-1, fdim + 1)
    return exterior[np.all(vflag[f2v[exterior]], axis=1)].astype(np.int32)


def _selector_facets(body: Body, r: Region) -> np.ndarray:
    """Local boundary facets of ``r``'s geometric selector alone (no filter, no combination)."""
    m = body.mesh
    fdim = m.topology.dim - 1
    if r.kind == "physical":
        if body.facet_tags is None or body.physical is None:
            raise SceneError(f"regions.{r.name}.physical", "the mesh carries no facet physical groups")
        if isinstance(r.physical, str):
            if r.physical not in body.physical:
                raise SceneError(f"regions.{r.name}.physical", f"no facet physical group named "
                                 f"'{r.physical}'; the mesh has {sorted(body.physical)}")
            tag = body.physical[r.physical]
        else:
            tag = int(r.physical)
        return np.unique(body.facet_tags.find(tag)).astype(np.int32)
    if r.kind in ("all", "normal", "combination"):
        return np.asarray(mesh.exterior_facet_indices(m.topology), dtype=np.int32)
    return np.unique(mesh.locate_entities_boundary(m, fdim, region_marker(r))).astype(np.int32)


def _select(body: Body, r: Region, regions: dict[str, Region], memo: dict[str, np.ndarray]) -> np.ndarray:
    """Sorted local facets of ``r``: its selector, narrowed by its normal filter and combinations."""
    if r.name in memo:
        return memo[r.name]
    facets = _selector_facets(body, r)
    if r.normal is not None and len(facets):
        cos = outward_normals(body.mesh, facets) @ np.asarray(r.normal)
        # a facet exactly at the limit angle stays in despite rounding of its normal
        facets = facets[cos >= np.cos(np.deg2rad(r.angle)) - 1e-12]
    for other in r.all_of:
        facets = np.intersect1d(facets, _select(body, regions[other], regions, memo))
    if r.any_of:
        facets = np.intersect1d(facets, np.unique(np.concatenate(
            [_select(body, regions[o], regions, memo) for o in r.any_of])))
    for other in r.none_of:
        facets = np.setdiff1d(facets, _select(body, regions[other], regions, memo))
    memo[r.name] = facets.astype(np.int32)
    return memo[r.name]


def locate_regions(body: Body, regions: dict[str, Region]) -> dict[str, np.ndarray]:
    """Local boundary facets (dim 2) of every region (a point region: those of its point, none in
    general); a non-point region that selects nothing on any rank is an error naming it."""
    m = body.mesh
    m.topology.create_connectivity(m.topology.dim - 1, m.topology.dim)
    if body.node_regions is not None:  # carried by the particles since t = 0 (combinations too)
        return {name: _facets_of_nodes(m, body.node_regions[name]) if r.kind != "point" else np.empty(0, np.int32)
                for name, r in regions.items()}
    memo: dict[str, np.ndarray] = {}
    out = {name: _select(body, r, regions, memo) for name, r in regions.items()}
    for name, r in regions.items():
        if r.kind != "point" and m.comm.allreduce(len(out[name]), op=MPI.SUM) == 0:
            raise SceneError(f"regions.{name}", f"selects no boundary facet of the mesh ({_describe(r)}); "
                             "check the coordinates and 'tol'")
    return out


def _describe(r: Region) -> str:
    """The parts of a region for a message: ``cylinder selector, normal filter, none_of``."""
    parts = [] if r.kind in ("normal", "combination") else [f"{r.kind} selector"]
    parts += ["normal filter"] * (r.normal is not None) + [k for k in ("all_of", "any_of", "none_of") if getattr(r, k)]
    return ", ".join(parts)


def locate_region_facets(body: Body, r: Region, regions: dict[str, Region] | None = None) -> np.ndarray:
    """Local boundary facets (dim 2) of region ``r`` (``regions``: the scene's, needed by a
    combination); a region selecting nothing anywhere is an error."""
    regions = {**(regions or {}), r.name: r}
    missing = [n for n in r.references if n not in regions]
    if missing:
        raise ValueError(f"region '{r.name}' combines {missing}: pass the scene's regions")
    if body.node_regions is not None:
        return locate_regions(body, {r.name: r})[r.name]
    return locate_regions(body, {n: regions[n] for n in _closure(r, regions)})[r.name]


def _closure(r: Region, regions: dict[str, Region]) -> list[str]:
    """``r`` and every region it is combined with, directly or through others."""
    seen, todo = [], [r.name]
    while todo:
        n = todo.pop()
        if n not in seen:
            seen.append(n)
            todo += list(regions[n].references)
    return seen


def region_counts(body: Body, regions: dict[str, Region]) -> dict[str, tuple[int, int]]:
    """(boundary facets, particles) each region selects on the whole mesh, summed over the ranks:
    a point region counts the particles within its tolerance, another the particles of its facets."""
    m = body.mesh
    fdim = m.topology.dim - 1
    m.topology.create_connectivity(fdim, 0)
    f2v = m.topology.connectivity(fdim, 0).array.reshape(-1, fdim + 1)
    own_f, own_v = m.topology.index_map(fdim).size_local, m.topology.index_map(0).size_local
    own_x = m.geometry.x[: m.geometry.index_map().size_local].T
    facets = locate_regions(body, regions)
    out = {}
    for name, r in regions.items():
        f = facets[name]
        if r.kind == "point":
            nf, nv = 0, int(np.count_nonzero(region_marker(r)(own_x)))
        else:  # each facet and vertex counted by its owner only
            v = np.unique(f2v[f])
            nf, nv = int(np.count_nonzero(f < own_f)), int(np.count_nonzero(v < own_v))
        out[name] = (m.comm.allreduce(nf, op=MPI.SUM), m.comm.allreduce(nv, op=MPI.SUM))
    return out
