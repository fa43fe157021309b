"""Named regions of a scene → boundary facets of the current mesh (PFEM: re-located each remesh)."""

from __future__ import annotations

import numpy as np

from ._dolfinx import MPI, mesh
from .geometry import Body
from .scene import SceneError
from .scene.schema import AXES, Region

__all__ = ["locate_region_facets", "region_marker", "tag_facets"]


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


def locate_region_facets(body: Body, r: Region) -> np.ndarray:
    """Local boundary facets (dim 2) of region ``r``; a region selecting nothing anywhere is an error."""
    m = body.mesh
    fdim = m.topology.dim - 1
    m.topology.create_connectivity(fdim, m.topology.dim)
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
