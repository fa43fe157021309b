"""Initial bodies of a scene as DOLFINx tetrahedral (3D) or triangular (2D) meshes (lengths in mm).

``box`` and ``mapped_box`` use DOLFINx's structured 6-tetrahedra split of each hexahedron (a 2D
box: 2 triangles per rectangle); ``cylinder`` and ``gmsh`` go through gmsh on rank 0 and are
distributed by DOLFINx. A 2D body lies in the x–y plane: its gmsh model is meshed in 2D and its
facet physical groups are curves.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._dolfinx import MPI, io, mesh
from .scene import SceneError
from .scene.schema import AXES, Geometry

__all__ = ["Body", "create_body", "node_dofs"]


def node_dofs(V) -> np.ndarray:
    """Geometry node → dof block of the P1 space ``V`` on its mesh, (nodes,) int32.

    The particles are the mesh nodes: P1 cell dofmaps pair nodes and dof blocks one to one, so
    a nodal array maps exactly. Computed once per space (kept on it) and shared by every effect.
    """
    cached = getattr(V, "_pfemx_node_dofs", None)
    if cached is None:
        m = V.mesh
        cached = np.empty(m.geometry.x.shape[0], dtype=np.int32)
        cached[m.geometry.dofmaps[0].ravel()] = V.dofmap.list.ravel()
        V._pfemx_node_dofs = cached
    return cached


@dataclass
class Body:
    """A mesh with the gmsh facet tags and physical names it came with (if any).

    A regenerated body (PFEM) carries instead the persistent id of each local geometry node
    (``node_ids``) and, per named region, which nodes belong to it (``node_regions``): regions
    are attached to the particles at t = 0 and follow them.
    """

    mesh: mesh.Mesh
    facet_tags: mesh.MeshTags | None = None
    physical: dict[str, int] | None = None
    node_ids: np.ndarray | None = None
    node_regions: dict[str, np.ndarray] | None = None


def _trilinear(corners: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Map unit-cube points ``xi`` (n, 3) onto the hexahedron with ``corners`` (8, 3), x fastest."""
    s, t, u = xi[:, 0:1], xi[:, 1:2], xi[:, 2:3]
    w = [(1 - s) * (1 - t) * (1 - u), s * (1 - t) * (1 - u), (1 - s) * t * (1 - u), s * t * (1 - u),
         (1 - s) * (1 - t) * u, s * (1 - t) * u, (1 - s) * t * u, s * t * u]
    return sum(wi * c for wi, c in zip(w, corners, strict=True))


def _from_gmsh_model(comm, gmsh, gdim=3) -> Body:
    data = io.gmsh.model_to_mesh(gmsh.model, comm, 0, gdim=gdim)
    physical = {name: grp.tag for name, grp in data.physical_groups.items() if grp.dim == gdim - 1}
    return Body(data.mesh, data.facet_tags, physical)


def create_body(comm: MPI.Comm, g: Geometry, base_dir: str = ".") -> Body:
    """Build the initial mesh of a :class:`~pfemx.scene.schema.Geometry`, then apply its
    ``transform`` (x', y', z' as formulas in x, y, z), e.g. a geometric imperfection."""
    body = _create(comm, g, base_dir)
    if g.transform is not None:
        x = body.mesh.geometry.x
        X = x.T.copy()
        for i, fn in enumerate(g.transform):
            x[:, i] = fn(0.0, X)
    return body


def _create(comm: MPI.Comm, g: Geometry, base_dir: str) -> Body:
    if g.type == "box" and g.dimension == 2:
        m = mesh.create_rectangle(comm, [list(g.lower), list(g.upper)], list(g.divisions), mesh.CellType.triangle)
        return Body(m)
    if g.type == "box":
        m = mesh.create_box(comm, [list(g.lower), list(g.upper)], list(g.divisions), mesh.CellType.tetrahedron)
        return Body(m)
    if g.type == "mapped_box":
        m = mesh.create_box(comm, [[0, 0, 0], [1, 1, 1]], list(g.divisions), mesh.CellType.tetrahedron)
        x = m.geometry.x
        x[:, :] = _trilinear(np.asarray(g.corners), x.copy())
        return Body(m)
    from .gmsh_session import gmsh_session

    with gmsh_session() as gmsh:
        gmsh.option.setNumber("General.Terminal", 0)
        try:
            if comm.rank == 0:
                gmsh.model.add("pfemx")
                if g.type == "cylinder":
                    d = [0.0, 0.0, 0.0]
                    d[AXES[g.axis]] = g.length
                    # a sector starts on the first axis after the cylinder's (x for axis z): with 90° the
                    # quarter model lies in x ≥ 0, y ≥ 0 and has symmetry planes x = 0 and y = 0
                    vol = gmsh.model.occ.addCylinder(0, 0, 0, *d, g.radius, angle=np.deg2rad(g.sector))
                    gmsh.model.occ.synchronize()
                    gmsh.model.addPhysicalGroup(3, [vol], 1, "body")
                else:
                    path = Path(g.file) if Path(g.file).is_absolute() else Path(base_dir) / g.file
                    if not path.is_file():
                        raise FileNotFoundError(f"scene key 'geometry.file': no file at '{path}'")
                    gmsh.open(str(path))
                    dim = g.dimension
                    if gmsh.model.getDimension() != dim:
                        raise SceneError("geometry.file", f"'{path}' holds a {gmsh.model.getDimension()}D model, "
                                         f"but geometry.dimension = {dim}")
                    if not gmsh.model.getPhysicalGroups(dim):
                        gmsh.model.addPhysicalGroup(dim, [t for _, t in gmsh.model.getEntities(dim)], 1, "body")
                if g.size > 0:
                    gmsh.option.setNumber("Mesh.MeshSizeMax", g.size)
                    gmsh.option.setNumber("Mesh.MeshSizeMin", 0.5 * g.size)
                if gmsh.model.mesh.getNodes()[0].size == 0 or g.type == "cylinder" or g.size > 0:
                    gmsh.model.mesh.generate(g.dimension)
            body = _from_gmsh_model(comm, gmsh, g.dimension)
        finally:
            if comm.rank == 0 and "pfemx" in gmsh.model.list():
                gmsh.model.remove()
    return body
