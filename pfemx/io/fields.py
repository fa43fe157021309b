"""Field output as a ParaView time series whose mesh may change at every step (PFEM).

Each output writes one ``.vtu`` piece per rank (meshio) and a ``.pvtu`` that joins them;
``fields.pvd`` lists every output with its time and is rewritten atomically after each,
so the series is readable at any moment, also after a failed run.
"""

from __future__ import annotations

import os
from pathlib import Path

import meshio
import numpy as np

from ..parallel import collective, on_root

__all__ = ["FieldSeries", "read_last_snapshot", "read_snapshot", "snapshot_times"]


class FieldSeries:
    """Appends snapshots ``(time, points, tets, point_data, cell_data)`` to ``DIR/fields.pvd``."""

    def __init__(self, out: Path, comm):
        self.out, self.comm = Path(out), comm
        self.dir = self.out / "fields"
        on_root(comm, self.dir.mkdir, parents=True, exist_ok=True)
        self.entries: list[tuple[float, str]] = []
        self.last_step: int | None = None  # step of the last snapshot written (every rank)

    def write(self, step: int, t: float, points: np.ndarray, tets: np.ndarray,
              point_data: dict[str, np.ndarray], cell_data: dict[str, np.ndarray]) -> None:
        """Write one snapshot; every array must be finite (a NaN field is never written)."""
        def finite():
            for name, a in {**point_data, **cell_data}.items():
                if not np.all(np.isfinite(a)):
                    raise FloatingPointError(f"field '{name}' holds NaN/Inf at step {step}: not written")

        collective(self.comm, finite)  # on every rank, also when one rank's part holds the NaN
        stem = f"step_{step:06d}"
        piece = f"{stem}_r{self.comm.rank}.vtu"
        kind = "triangle" if tets.shape[1] == 3 else "tetra"  # a 2D body: triangles in z = 0
        # ParaView draws 3-vectors: a 2D body's vectors get a zero z component
        point_data = {k: np.pad(v, ((0, 0), (0, 1))) if v.ndim == 2 and v.shape[1] == 2 else v
                      for k, v in point_data.items()}
        # every rank's piece, then rank 0's index files; an error on any rank (a full disk) is
        # raised on all of them instead of leaving the others waiting
        collective(self.comm, meshio.write, self.dir / piece, meshio.Mesh(
            points.astype(np.float64), [(kind, tets.astype(np.int64))],
            point_data={k: np.ascontiguousarray(v, dtype=np.float64) for k, v in point_data.items()},
            cell_data={k: [np.ascontiguousarray(v, dtype=np.float64)] for k, v in cell_data.items()}),
            binary=True)
        on_root(self.comm, self._write_index, stem, t, point_data, cell_data)
        self.last_step = step

    def _write_index(self, stem, t, point_data, cell_data):
        self._write_pvtu(stem, point_data, cell_data)
        self.entries.append((t, f"fields/{stem}.pvtu"))
        self._write_pvd()

    def resume(self, entries: list[tuple[float, str]]) -> None:
        """Continue a series from a checkpoint: its entries (later snapshots are dropped)."""
        self.entries = list(entries)
        if self.comm.rank == 0:
            self._write_pvd()
        self.comm.Barrier()

    def _write_pvtu(self, stem, point_data, cell_data):
        def arrays(data):
            return "".join(
                f'      <PDataArray type="Float64" Name="{k}" '
                f'NumberOfComponents="{1 if v.ndim == 1 else v.shape[1]}"/>\n'
                for k, v in data.items())
        pieces = "".join(f'    <Piece Source="{stem}_r{r}.vtu"/>\n' for r in range(self.comm.size))
        text = ('<?xml version="1.0"?>\n<VTKFile type="PUnstructuredGrid" version="1.0" '
                'byte_order="LittleEndian" header_type="UInt64">\n  <PUnstructuredGrid GhostLevel="0">\n'
                f"    <PPointData>\n{arrays(point_data)}    </PPointData>\n"
                f"    <PCellData>\n{arrays(cell_data)}    </PCellData>\n"
                '    <PPoints>\n      <PDataArray type="Float64" NumberOfComponents="3"/>\n    </PPoints>\n'
                f"{pieces}  </PUnstructuredGrid>\n</VTKFile>\n")
        (self.dir / f"{stem}.pvtu").write_text(text)

    def _write_pvd(self):
        rows = "".join(f'    <DataSet timestep="{t!r}" part="0" file="{f}"/>\n' for t, f in self.entries)
        text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                f"{rows}  </Collection>\n</VTKFile>\n")
        tmp = self.out / "fields.pvd.tmp"
        tmp.write_text(text)
        os.replace(tmp, self.out / "fields.pvd")


def snapshot_times(out: Path) -> list[float]:
    """Times [s] of the snapshots of ``out/fields.pvd``, in the order they were written."""
    import xml.etree.ElementTree as ET

    return [float(e.get("timestep")) for e in ET.parse(Path(out) / "fields.pvd").getroot().iter("DataSet")]


def read_snapshot(out: Path, index: int = -1):
    """Snapshot ``index`` of ``out/fields.pvd`` (as in :func:`snapshot_times`; −1 the last), its
    per-rank pieces joined: ``(points, tets, point_data, cell_data)`` (particles of the ranks'
    pieces concatenated, tets renumbered)."""
    import xml.etree.ElementTree as ET

    out = Path(out)
    name = list(ET.parse(out / "fields.pvd").getroot().iter("DataSet"))[index].get("file")
    pts, tets, pdata, cdata, off = [], [], {}, {}, 0
    for piece in sorted((out / name).parent.glob(Path(name).stem + "_r*.vtu")):
        m = meshio.read(piece)
        pts.append(m.points)
        tets.append(m.cells_dict.get("tetra", m.cells_dict.get("triangle")) + off)
        off += len(m.points)
        for k, v in m.point_data.items():
            pdata.setdefault(k, []).append(v)
        for k, v in m.cell_data.items():
            cdata.setdefault(k, []).append(v[0])
    return (np.vstack(pts), np.vstack(tets), {k: np.concatenate(v) for k, v in pdata.items()},
            {k: np.concatenate(v) for k, v in cdata.items()})


def read_last_snapshot(out: Path):
    """:func:`read_snapshot` of the last snapshot."""
    return read_snapshot(out, -1)
