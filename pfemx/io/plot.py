"""Plots to PNG (matplotlib, headless): history columns against each other, and the kernels that
put a tetrahedral field snapshot on a plane section as a continuous P1 field.

Section of a snapshot (:func:`plane_section`): the plane x_k = c cuts a tetrahedron whose nodes
lie on both sides of it in a triangle (one node apart from the other three) or a quadrilateral
(two and two), split in two triangles. Their vertices are the points where the plane crosses the
tetrahedron's edges, x = x_a + τ (x_b − x_a) with τ = s_a / (s_a − s_b) and s = x_k − c, and a
nodal (P1) field takes the value f_a + τ (f_b − f_a) there: the restriction of the P1 field to the
plane, continuous across the section's triangles. A cell-wise constant field (the plastic strain
of each element) becomes a nodal one first by :func:`nodal_average`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .history import read_history

__all__ = ["nodal_average", "plane_section", "plot_history", "tool_profile"]


def plot_history(csv_path, x: str, ys: list[str] | str, out, *, labels: list[str] | None = None,
                 title: str | None = None) -> Path:
    """Draw ``ys`` against ``x`` from one or more ``history.csv`` files; returns the PNG path.

    ``csv_path`` may be a list of files (one line per file and column), e.g. to compare
    formulations. Unknown columns raise ``KeyError`` naming the columns that exist.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = csv_path if isinstance(csv_path, (list, tuple)) else [csv_path]
    ys = [ys] if isinstance(ys, str) else list(ys)
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for i, p in enumerate(paths):
        h = read_history(p)
        for col in [x, *ys]:
            if col not in h:
                raise KeyError(f"column '{col}' not in {p}; columns: {sorted(h)}")
        for y in ys:
            lab = (labels[i] if labels else Path(p).parent.name) + (f": {y}" if len(ys) > 1 else "")
            ax.plot(h[x], h[y], marker="o", ms=3, label=lab)
    ax.set_xlabel(x)
    ax.set_ylabel(ys[0] if len(ys) == 1 else "value")
    if title:
        ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out)
    plt.close(fig)
    return out


def _volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Volumes |det(x₁ − x₀, x₂ − x₀, x₃ − x₀)| / 6 of the tetrahedra [mm³]; of triangles (3 columns,
    in the x–y plane) the areas |det(x₁ − x₀, x₂ − x₀)| / 2 [mm²]."""
    if tets.shape[1] == 3:
        x = points[tets][:, :, :2]
        return np.abs(np.linalg.det(x[:, 1:] - x[:, :1])) / 2.0
    x = points[tets]
    return np.abs(np.linalg.det(x[:, 1:] - x[:, :1])) / 6.0


def nodal_average(points, tets, cell_values) -> np.ndarray:
    """Nodal (P1) values of a field constant on each tetrahedron or triangle (the lumped L² projection).

    The value at node i is

        f_i = Σ_{c ∋ i} V_c f_c / Σ_{c ∋ i} V_c,

    with V_c the volume of cell c [mm³] (a triangle's area [mm²]). With the lumped mass
    m_i = Σ_{c ∋ i} V_c / 4 (triangles: / 3) it keeps the integral, Σ_i m_i f_i = Σ_c V_c f_c, and
    the bounds min f_c ≤ f_i ≤ max f_c.

    Args:
        points: node coordinates ``(n, 3)`` [mm].
        tets: tetrahedra ``(m, 4)`` or triangles ``(m, 3)``, indices into ``points``.
        cell_values: one value per tetrahedron ``(m,)`` (any unit; the result has it).

    Returns:
        ``(n,)`` nodal values; NaN at a node that no tetrahedron holds.
    """
    points, tets = np.asarray(points, dtype=float), np.asarray(tets, dtype=np.int64)
    f = np.asarray(cell_values, dtype=float)
    if f.shape != (len(tets),):
        raise ValueError(f"cell_values: expected one value per tetrahedron ({len(tets)},), got shape {f.shape}")
    V = _volumes(points, tets)
    k = tets.shape[1]
    num = np.bincount(tets.ravel(), weights=np.repeat(V * f, k), minlength=len(points))
    den = np.bincount(tets.ravel(), weights=np.repeat(V, k), minlength=len(points))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), np.nan)


def plane_section(points, tets, point_values: dict | None = None, *, axis: int = 2, offset: float = 0.0):
    """The section of a tetrahedral mesh by the plane x_axis = offset, with nodal fields on it.

    A node on the plane (s = 0) counts as below it, so each piece of the plane is cut from one
    tetrahedron only: the section has no gaps and no overlaps, also when the plane holds mesh
    faces (the faces of the tetrahedra above it).

    Args:
        points: node coordinates ``(n, 3)`` [mm].
        tets: tetrahedra ``(m, 4)``, indices into ``points``.
        point_values: nodal fields by name, each ``(n,)``.
        axis: 0, 1 or 2, the coordinate normal to the plane.
        offset: the plane's position along that axis [mm].

    Returns:
        ``(x, triangles, values)``: section points ``(k, 3)`` [mm] (one per cut mesh edge),
        triangles ``(t, 3)`` into them, and each field's values at the points ``(k,)``.
    """
    points, tets = np.asarray(points, dtype=float), np.asarray(tets, dtype=np.int64)
    if axis not in (0, 1, 2):
        raise ValueError(f"axis: expected 0, 1 or 2, got {axis!r}")
    point_values = dict(point_values or {})
    for name, v in point_values.items():
        if np.shape(v) != (len(points),):
            raise ValueError(f"point_values[{name!r}]: expected one value per point ({len(points)},), "
                             f"got shape {np.shape(v)}")
    s = points[:, axis] - offset
    above = s > 0.0
    n_above = above[tets].sum(axis=1)
    cut = (n_above > 0) & (n_above < 4)
    k = n_above[cut]
    # the nodes of each cut tetrahedron, those above the plane first
    order = np.argsort(~above[tets[cut]], axis=1, kind="stable")
    v = np.take_along_axis(tets[cut], order, axis=1)
    one, three, two = k == 1, k == 3, k == 2
    # a triangle's three crossed edges, each as (node above, node on or below): the lone node above
    # to the three others, or the three above to the lone node below
    tri_edges = [np.stack([np.repeat(v[one, :1], 3, axis=1), v[one, 1:]], axis=-1),
                 np.stack([v[three, :3], np.repeat(v[three, 3:], 3, axis=1)], axis=-1)]
    # a quadrilateral's four crossed edges in cyclic order (a c, a d, b d, b c), split along a c – b d
    a, b, c, d = v[two].T
    quad = np.stack([np.stack([a, c], -1), np.stack([a, d], -1), np.stack([b, d], -1), np.stack([b, c], -1)], axis=1)
    tri_edges += [quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]]
    edges = np.concatenate(tri_edges).reshape(-1, 2)  # (3 t, 2): crossed mesh edges, (above, on or below)
    n = len(points)
    # one section point per crossed edge, and one per node on the plane (all its edges end there)
    on = s[edges[:, 1]] == 0.0
    key = np.where(on, n * n + edges[:, 1], edges[:, 0] * n + edges[:, 1])
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    ea, eb = edges[first].T
    tau = np.where(on[first], 1.0, s[ea] / (s[ea] - s[eb]))  # s_a > 0 ≥ s_b: s_a − s_b > 0
    x = points[ea] + tau[:, None] * (points[eb] - points[ea])
    x[on[first]] = points[eb[on[first]]]
    x[:, axis] = offset
    values = {}
    for name, f in point_values.items():
        f = np.asarray(f, dtype=float)
        values[name] = np.where(on[first], f[eb], f[ea] + tau * (f[eb] - f[ea]))
    return x, inverse.reshape(-1, 3), values


def tool_profile(tool, length: float, n_arc: int = 48) -> np.ndarray:
    """Outline of a :class:`pfemx.tools.CuttingTool` in its profile plane, a polyline ``(2 + n_arc, 3)`` [mm].

    The polyline runs along the flank face from ``length`` behind its tangent point, the tip arc (radius R about the tip
    centre C), the rake face up to ``length`` beyond its tangent point.

    In the tool's profile coordinates (e₁ along the cut, e₂ = f, origin C; seed Fig. 3) the rake
    face touches the tip circle at R n_r and runs along t_r, the flank face at R n_f along t_f:
    n_r = (cos γ, sin γ), t_r = (−sin γ, cos γ), n_f = (−sin α, −cos α), t_f = (−cos α, sin α); the
    arc spans the angles from n_f to n_r through the tip sector (90° + γ + α).

    Args:
        tool: the tool at the position to draw (``tip`` the tip centre C [mm]).
        length: how far each face is drawn from its tangent point [mm].
        n_arc: points on the tip arc.
    """
    g, a = np.radians(tool.rake_angle), np.radians(tool.flank_angle)
    R = tool.radius
    n_r, t_r = np.array([np.cos(g), np.sin(g)]), np.array([-np.sin(g), np.cos(g)])
    n_f, t_f = np.array([-np.sin(a), -np.cos(a)]), np.array([-np.cos(a), np.sin(a)])
    th_f, th_r = np.arctan2(n_f[1], n_f[0]), np.arctan2(n_r[1], n_r[0])
    th_r = th_r + 2 * np.pi if th_r < th_f else th_r
    th = np.linspace(th_f, th_r, n_arc)
    y = np.vstack([R * n_f + length * t_f, R * np.column_stack([np.cos(th), np.sin(th)]), R * n_r + length * t_r])
    return np.asarray(tool.tip) + y @ np.asarray(tool.frame)[:2]
