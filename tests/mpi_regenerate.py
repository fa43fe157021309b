"""One PFEM regeneration of a deformed Taylor bar, on however many ranks it is launched with.

Usage: ``[mpiexec -n N] python tests/mpi_regenerate.py OUT.npz``. The bar is bent by a
prescribed map of the positions (the same at every particle whatever the partition), so every
rank count gathers the same cloud; rank 0 remeshes it (refinement, removal, smoothing, sliver
control) and the new mesh is distributed. The new cloud, gathered again, is written on rank 0:
its particles, their ids and the canonical cells must not depend on the partition, bit for bit.
"""

import sys
from pathlib import Path

import numpy as np

from pfemx import load_scene
from pfemx._dolfinx import MPI
from pfemx.geometry import create_body
from pfemx.remesh.adapter import gather_cloud
from pfemx.remesh.particles import local_size
from pfemx.simulation import _criteria, _Model, regenerate

TAYLOR = Path(__file__).resolve().parents[1] / "demos" / "taylor" / "taylor.toml"


def main(out: str) -> None:
    comm = MPI.COMM_WORLD
    scene = load_scene(TAYLOR).replace(**{"geometry.size": 1.2, "remesh.every": 1})
    timers = {}
    model = _Model(scene, create_body(comm, scene.geometry, scene.base_dir), timers)
    x = model.mech.mesh.geometry.x
    # barrel the bar's foot and shear it a little: elements grow (insertion) and shrink (removal)
    z = x[:, 2] / comm.allreduce(x[:, 2].max(), op=MPI.MAX)
    s = 1.0 + 0.8 * np.exp(-6.0 * z)
    x[:, 0] *= s
    x[:, 1] *= s
    x[:, 2] *= 1.0 - 0.45 * np.exp(-4.0 * z)
    x[:, 0] += 0.3 * z * x[:, 2]
    cloud = gather_cloud(model.mech.mesh, model.mech.node_ids, {}, {})
    h_mean = comm.bcast(float(local_size(cloud.x, cloud.cells).mean()) if comm.rank == 0 else None, root=0)
    new, report = regenerate(model, _criteria(scene, h_mean, model.find("plasticity") is not None))
    assert report is not None, "the regeneration failed"
    result = gather_cloud(new.mech.mesh, new.mech.node_ids, {}, {})
    if comm.rank == 0:
        order = np.argsort(result.ids)
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        cells = np.sort(rank[result.cells], axis=1)  # by particle id: independent of the node order
        cells = cells[np.lexsort(cells.T[::-1])]
        np.savez(out, x=result.x[order], ids=result.ids[order], cells=cells,
                 inserted=report.inserted, removed=report.removed, smoothed=report.smoothed)


if __name__ == "__main__":
    main(sys.argv[1])
