"""Removal by an error estimator (seed §2.5, Box 1 step 2 "optional"; Zienkiewicz and Zhu).

The element values σ_e of a scalar cell field (ēᵖ, or the isochoric stress norm) are recovered at
the particles by the superconvergent patch recovery: at particle i the linear polynomial

    σ*(x) = a_i + g_i · (x − x_i)

is fitted by least squares, weighted by the volumes v_e, to the values at the centroids c_e of
the elements around i (its patch), and σ*_i = a_i. The fit reproduces a linear field exactly.
The error of element e is the distance of the recovered field at its centroid from its value,
relative to the field's scale (the volume-weighted RMS of σ_e over the mesh),

    ε_e = |¼ Σ_{k ∈ e} σ*_k − σ_e| / σ_ref,    σ_ref = (Σ v_e σ_e² / Σ v_e)^½

and a particle whose patch's mean error ε̄_i = mean_{e ∋ i} ε_e is below the tolerance (seed:
ε_tol ≈ 2 %) is where the solution is resolved well enough to lose it. For the triangles of a 2D
body the fit is in the xy-plane (σ* = a + g · (x − x_i) with g in 2D), weighted by areas, and the
centroid mean is over three vertices.
"""

from __future__ import annotations

import numpy as np

from .particles import independent_set
from .quality import volumes
from .sizing import mesh_edges

__all__ = ["FIELDS", "field_values", "patch_errors", "recover", "zz_removals"]

#: the cell fields the estimator compares: name → what it is computed from
FIELDS = {"ep": "the equivalent plastic strain ēᵖ (cell field 'ep')",
          "stress": "the isochoric stress norm ‖dev b̄ᵉ‖ = ‖τ′‖/μ (cell fields 'b', 'J')"}


def field_values(cell_data: dict, field: str, n_cells: int) -> np.ndarray | None:
    """(c,) the estimator's field on the cells: ēᵖ for ``"ep"``; for ``"stress"`` the Frobenius
    norm of dev b̄ᵉ, b̄ᵉ = J^(−2/3) bᵉ (for a neo-Hookean solid the Kirchhoff stress deviator is
    τ′ = μ dev b̄ᵉ, so its norm over μ; the relative error does not depend on μ). None when the
    state does not hold the field."""
    if field == "ep":
        return np.asarray(cell_data["ep"]).reshape(n_cells, -1)[:, 0] if "ep" in cell_data else None
    if field == "stress":
        if "b" not in cell_data or "J" not in cell_data:
            return None
        b = np.asarray(cell_data["b"]).reshape(n_cells, 3, 3)
        J = np.asarray(cell_data["J"]).reshape(n_cells, -1)[:, 0]
        bb = b * J[:, None, None] ** (-2.0 / 3.0)
        dev = bb - np.trace(bb, axis1=1, axis2=2)[:, None, None] / 3.0 * np.eye(3)
        return np.linalg.norm(dev, axis=(1, 2))
    raise ValueError(f"error estimator field must be one of {sorted(FIELDS)}, got {field!r}")


def recover(x: np.ndarray, cells: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(n,) the patch-recovered nodal field σ*_i (module docstring): the volume-weighted least-
    squares linear fit to the centroid values of the elements around each particle, evaluated at
    the particle. The normal equations A_i [a_i, s_i g_i] = r_i (gradient scaled by the patch
    size s_i for conditioning) are solved by the pseudo-inverse; at a particle whose centroids do
    not span 3D (a box corner) σ*_i is the mean of its neighbours' fits evaluated at x_i (where
    they have none either, the minimum-norm fit)."""
    n = len(x)
    dim = cells.shape[1] - 1  # (a 2D body's triangles: the fit is in the xy-plane)
    v = volumes(x, cells)
    c = x[cells].mean(axis=1)
    node = cells.ravel()
    elem = np.repeat(np.arange(len(cells)), cells.shape[1])
    d = (c[elem] - x[node])[:, :dim]
    s = np.sqrt(np.bincount(node, weights=np.einsum("ij,ij->i", d, d), minlength=n)
                / np.maximum(np.bincount(node, minlength=n), 1))
    p = np.column_stack([np.ones(len(node)), d / np.maximum(s[node], 1e-300)[:, None]])
    w = v[elem]
    A = np.zeros((n, dim + 1, dim + 1))
    np.add.at(A, node, w[:, None, None] * p[:, :, None] * p[:, None, :])
    r = np.zeros((n, dim + 1))
    np.add.at(r, node, (w * values[elem])[:, None] * p)
    coef = np.einsum("nij,nj->ni", np.linalg.pinv(A, rcond=1e-10, hermitian=True), r)
    star = coef[:, 0]
    # a patch whose centroids do not span 3D (a box corner: one or two tets) cannot fit a plane;
    # as in ZZ's recovery at boundary nodes, take there the mean of the neighbours' fits at x_i
    lam = np.linalg.eigvalsh(A)
    full = lam[:, 0] > 1e-8 * np.maximum(lam[:, -1], 1e-300)
    e = mesh_edges(cells)
    i, j = np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]])
    use = ~full[i] & full[j]
    i, j = i[use], j[use]
    grad = coef[:, 1:] / np.maximum(s, 1e-300)[:, None]
    fit = coef[j, 0] + np.einsum("ij,ij->i", grad[j], (x[i] - x[j])[:, :dim])
    count = np.bincount(i, minlength=n)
    mean = np.bincount(i, weights=fit, minlength=n) / np.maximum(count, 1)
    return np.where(count > 0, mean, star)


def patch_errors(x: np.ndarray, cells: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The relative element errors ε_e (c,) and their patch means ε̄_i (n,) (module docstring;
    a particle in no element gets ∞)."""
    n = len(x)
    v = volumes(x, cells)
    ref = np.sqrt(np.sum(v * values**2) / max(np.sum(v), 1e-300))
    star = recover(x, cells, values)
    err = np.abs(star[cells].mean(axis=1) - values) / max(ref, 1e-300)
    count = np.bincount(cells.ravel(), minlength=n)
    total = np.bincount(cells.ravel(), weights=np.repeat(err, cells.shape[1]), minlength=n)
    with np.errstate(divide="ignore", invalid="ignore"):
        return err, np.where(count > 0, total / np.maximum(count, 1), np.inf)


def zz_removals(x: np.ndarray, cells: np.ndarray, values: np.ndarray, tolerance: float, removable: np.ndarray,
                room: np.ndarray) -> np.ndarray:
    """(n,) the particles the estimator removes: those ``removable`` (interior, not fixed, out of
    contact — the caller's choice) with ``room`` (removing them keeps the mesh within the size
    field) whose patch's mean error ε̄_i is below ``tolerance``, as a maximal independent set
    (rounds of the candidates with a smaller error, then index, than every candidate neighbour,
    their neighbours then out of the running): no two neighbours go together, so no hole opens."""
    _, mean = patch_errors(x, cells, values)
    pool = removable & room & (mean < tolerance)
    e = mesh_edges(cells)
    rank = np.empty(len(x), dtype=np.int64)
    rank[np.lexsort((np.arange(len(x)), mean))] = np.arange(len(x))  # error, then index
    return independent_set(e, pool, rank)
