"""Named regions of a scene → boundary facets of the current mesh (PFEM: re-located each remesh)."""

from __future__ import annotations

import numpy as np

from ._dolfinx import MPI, mesh
from .geometry import Body
from .scene import SceneError
from .scene.schema import AXES, Region

__all__ = ["BoundaryTags", "locate_region_facets", "node_to_vertex", "region_marker", "tag_facets"]


class BoundaryTags:
    """One facet meshtags for every boundary integral of a mesh (DOLFINx wants a single one per
    integral type in a form), with overlapping groups allowed.

    Effects ``request`` facet groups while they are built; each facet is tagged by the set of
    groups it belongs to, and ``measure(group)`` integrates over every tag whose set contains the
    group. Call ``measure`` only after all requests (the tags are frozen at the first call).
    """

    def __init__(self, m: mesh.Mesh):
        self.mesh, self.groups, self._ds, self._ids = m, [], None, None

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
        return self._ds(ids if ids else (-1,), metadata=metadata)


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
    """A vectorized marker ``x (3, n) -> bool (n)`` selecting the region's points."""
    if r.kind == "plane":
        ax, val = AXES[r.axis], r.value
        return lambda x: np.abs(x[ax] - val) <= r.tol
    if r.kind == "box":
        lo, hi = np.asarray(r.lower)[:, None] - r.tol, np.asarray(r.upper)[:, None] + r.tol
        return lambda x: np.all((x >= lo) & (x <= hi), axis=0)
    if r.kind == "point":
        p = np.asarray(r.point)[:, None]
        return lambda x: np.linalg.norm(x - p, axis=0) <= r.tol
    if r.kind == "all":
        return lambda x: np.ones(x.shape[1], dtype=bool)
    raise ValueError(f"region '{r.name}' of kind '{r.kind}' has no geometric marker")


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


def locate_region_facets(body: Body, r: Region) -> np.ndarray:
    """Local boundary facets (dim 2) of region ``r``; a region selecting nothing anywhere is an error."""
    m = body.mesh
    fdim = m.topology.dim - 1
    m.topology.create_connectivity(fdim, m.topology.dim)
    if body.node_regions is not None:
        return _facets_of_nodes(m, body.node_regions[r.name]) if r.kind != "point" else np.empty(0, np.int32)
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
        facets = body.facet_tags.find(tag)
    else:
        facets = mesh.locate_entities_boundary(m, fdim, region_marker(r))
    if r.kind != "point" and m.comm.allreduce(len(facets), op=MPI.SUM) == 0:
        raise SceneError(f"regions.{r.name}", f"selects no boundary facet of the mesh ({r.kind} selector); "
                         "check the coordinates and 'tol'")
    return np.asarray(facets, dtype=np.int32)
