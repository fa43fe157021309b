"""Between a distributed DOLFINx mesh and the particle cloud (seed §2.1: particles are the nodes).

``gather_cloud`` collects the owned particles (by persistent id) and owned cells of every rank
on rank 0 as a :class:`Cloud`; ``distribute_cloud`` builds the new mesh from a cloud held on
rank 0 (DOLFINx partitions it) and hands each rank the values of its own nodes and cells.
Nothing is searched geometrically: ``geometry.input_global_indices`` and
``topology.original_cell_index`` say which cloud particle and which cloud cell each local
node and cell is, and a P1 cell keeps its node order (checked in the tests).
"""

from __future__ import annotations

from dataclasses import dataclass

import basix.ufl
import numpy as np
import ufl

from .._dolfinx import mesh
from .cloud import Cloud

__all__ = ["LocalState", "distribute_cloud", "gather_cloud"]


@dataclass
class LocalState:
    """One rank's share of a cloud: values per local geometry node and per local cell."""

    mesh: mesh.Mesh
    ids: np.ndarray  # persistent particle id of each local geometry node
    nodal: dict[str, np.ndarray]
    cell_data: dict[str, np.ndarray]


def gather_cloud(m: mesh.Mesh, ids: np.ndarray, nodal: dict[str, np.ndarray],
                 cell_data: dict[str, np.ndarray], fixed_ids: np.ndarray | None = None) -> Cloud | None:
    """The cloud of the whole body on rank 0 (None elsewhere).

    Args:
        m: the current (moved) mesh.
        ids: (local nodes,) persistent particle id of every local geometry node (ghosts too).
        nodal: name → (local nodes, k) values at the geometry nodes.
        cell_data: name → (local cells, k) values per local cell.
        fixed_ids: ids of particles that must survive the regeneration (probes, point regions).
    """
    comm = m.comm
    n_own = m.geometry.index_map().size_local
    n_cells = m.topology.index_map(m.topology.dim).size_local  # tetrahedra, or triangles of a 2D body
    cells = ids[m.geometry.dofmaps[0][:n_cells]]
    send = (ids[:n_own], m.geometry.x[:n_own, :3], {k: v[:n_own] for k, v in nodal.items()},
            cells, {k: v[:n_cells] for k, v in cell_data.items()})
    parts = comm.gather(send, root=0)
    if comm.rank != 0:
        return None
    pid = np.concatenate([p[0] for p in parts])
    order = np.argsort(pid, kind="stable")
    pid = pid[order]
    if len(pid) > 1 and np.any(pid[1:] == pid[:-1]):
        raise RuntimeError("gather_cloud: a particle id is owned by two ranks")
    x = np.concatenate([p[1] for p in parts])[order]
    nod = {k: np.concatenate([p[2][k] for p in parts])[order] for k in nodal}
    cells_global = np.searchsorted(pid, np.concatenate([p[3] for p in parts]))
    # cells in a canonical order (by their sorted particle ids), whatever the partition: the
    # regeneration's sums over cells (local sizes, nodal means) then round the same way on any
    # number of ranks, so its discrete decisions (which particle of a close pair goes) do not
    # depend on it
    key = np.sort(cells_global, axis=1)
    corder = np.lexsort(key.T[::-1])
    cells_global = cells_global[corder]
    cd = {k: np.concatenate([p[4][k] for p in parts])[corder] for k in cell_data}
    fixed = np.isin(pid, fixed_ids) if fixed_ids is not None else None
    return Cloud(x, cells_global, nod, cd, pid, fixed)


def distribute_cloud(comm, cloud: Cloud | None) -> LocalState:
    """A new DOLFINx mesh from the cloud on rank 0, with each rank's node and cell values."""
    # tetrahedra, or the triangles of a 2D body (lying in z = 0: its mesh has 2 coordinates)
    tdim = comm.bcast(cloud.cells.shape[1] - 1 if comm.rank == 0 else None, root=0)
    if comm.rank == 0:
        cells, x = np.ascontiguousarray(cloud.cells, dtype=np.int64), np.ascontiguousarray(cloud.x[:, :tdim])
        payload = (cloud.ids, cloud.nodal, cloud.cell_data)
    else:
        cells, x, payload = np.empty((0, tdim + 1), dtype=np.int64), np.empty((0, tdim)), None
    # a fresh ufl.Mesh per mesh (DOLFINx: never share one between two meshes)
    cell = "tetrahedron" if tdim == 3 else "triangle"
    element = ufl.Mesh(basix.ufl.element("Lagrange", cell, 1, shape=(tdim,)))
    m = mesh.create_mesh(comm, cells, element, x)
    ids, nodal, cell_data = comm.bcast(payload, root=0)
    nodes = np.asarray(m.geometry.input_global_indices, dtype=np.int64)
    n_cells = m.topology.index_map(tdim).size_local + m.topology.index_map(tdim).num_ghosts
    src = np.asarray(m.topology.original_cell_index, dtype=np.int64)[:n_cells]
    return LocalState(m, ids[nodes], {k: v[nodes] for k, v in nodal.items()},
                      {k: v[src] for k, v in cell_data.items()})
