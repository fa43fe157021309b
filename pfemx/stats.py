"""Steady-state statistics of a history column: a cutting force you can quote as F̄ ± ci.

A cut's history (force per step, say) starts with a transient (chip formation) and then
fluctuates about a steady level; the fluctuations are correlated from step to step, so the iid
standard error s/√n of the mean is too small by √τ_int (τ_int the integrated autocorrelation
time in rows). This module finds the steady window, then gives the mean, the standard deviation
of the samples and a confidence interval of the mean from non-overlapping batch means, which
stays valid under correlation. Pure functions over numpy arrays; no DOLFINx, units-agnostic (the
results carry the units of y; t is time, tool travel, or any increasing abscissa).

Time weighting. Row k of a history closes step k, which spans (t_{k−1}, t_k] with duration
w_k = Δt_k (the history's ``dt`` column, or t_k − t_{k−1}). Steps are cut back where the solve is
hard, so rows are not evenly spaced in t and the plain row average over-weights the cutback
stretches. Every average here is weighted by w_k, i.e. the exact time average of the step-held
signal (y = y_k on (t_{k−1}, t_k]),

    ȳ = Σ_k w_k y_k / W,   W = Σ_k w_k,                                                   (1)

which is the average over travel of a force when t is time at constant cutting speed. With equal
steps (1) is the row average; pass ``weights=None`` to :func:`batch_means` for plain rows.

Steady window (:func:`steady_window`): declared as start < t ≤ end, or detected: twice the MSER-5
truncation (White 1997; White, Cobb & Spratt 2000; see :func:`mser_truncation` and why twice in
:func:`steady_window`).

Confidence interval (:func:`batch_means`): the window's n rows are cut into B contiguous batches
j with durations W_j and means m_j. For batches longer than the correlation time the m_j are
nearly independent with Var(m_j) ≈ c/W_j, so

    sem² = Σ_j W_j (m_j − ȳ)² / ((B − 1) W),   ci = t_{B−1, (1+p)/2} · sem,                  (2)

with t the Student quantile at B − 1 degrees of freedom and p the confidence (for equal W_j (2)
is the textbook Σ(m_j − ȳ)²/(B(B − 1))).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["SteadyStats", "batch_means", "integrated_autocorrelation_time", "mser_truncation", "steady_stats",
           "steady_window", "step_weights"]

#: fewest rows a window may hold (5 batches of 2 rows)
MIN_ROWS = 10
#: rows averaged per MSER batch (MSER-5: smooths the row noise the rule would otherwise chase)
MSER_BATCH = 5
#: the detected window starts at this multiple of the MSER truncation (its bias is then negligible: steady_window)
MSER_SAFETY = 2
#: batch bounds (Schmeiser 1982: beyond ~30 batches the t quantile gains little, the batch size bias grows)
MIN_BATCHES, MAX_BATCHES = 5, 30
#: a batch spans at least this many integrated autocorrelation times (keeps the bias of (2) below ~5 %)
BATCH_TAUS = 10.0
#: Sokal's window constant for τ_int: sum the autocorrelation up to lag M ≥ c τ_int(M)
SOKAL_C = 5.0


@dataclass(frozen=True)
class SteadyStats:
    """Mean ± confidence interval of a history column over a window (units of y unless noted).

    Attributes:
        mean: time-weighted mean (1) of the window.
        std: time-weighted standard deviation of the samples (the fluctuation amplitude).
        sem: standard error of the mean from batch means (2), correlation included.
        ci: half-width of the confidence interval, t_{B−1} · sem.
        low: mean − ci.
        high: mean + ci.
        confidence: confidence level of ``ci`` (e.g. 0.95).
        n: rows in the window.
        n_batches: batches B (the CI has B − 1 degrees of freedom).
        batch_size: rows in the shortest batch.
        tau_int: integrated autocorrelation time [rows] (Sokal's windowed estimate), 1 for iid rows.
        n_eff: effective sample size (std/sem)², the number of iid rows that would give this sem.
        t0: start of the averaged span [units of t] (the start of the first row's step), None without t.
        t1: end of the averaged span [units of t] (the last row's t), None without t.
        rows: the window as the half-open row range (i0, i1) of the full series, y[i0:i1].
        window: how the window came about: "declared", "mser" or "all" (the rows as given).
        at_limit: the MSER truncation is the latest allowed one: no steady level was found within
            the allowed part (a drift, or a transient longer than the run allows); do not quote.
    """

    mean: float
    std: float
    sem: float
    ci: float
    low: float
    high: float
    confidence: float
    n: int
    n_batches: int
    batch_size: int
    tau_int: float
    n_eff: float
    t0: float | None = None
    t1: float | None = None
    rows: tuple[int, int] | None = None
    window: str = "all"
    at_limit: bool = False

    def as_dict(self) -> dict:
        """Plain dict for ``summary.json`` (rows as a list, non-finite floats as None: strict JSON)."""
        d = asdict(self)
        d["rows"] = list(self.rows) if self.rows is not None else None
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


# ----------------------------------------------------------------------------------------
# input checks: one-line messages naming the argument


def _series(name: str, a, n: int | None = None) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {a.shape}")
    if n is not None and len(a) != n:
        raise ValueError(f"{name}: expected {n} values (one per row of y), got {len(a)}")
    return a


def _finite(name: str, a: np.ndarray) -> None:
    bad = np.flatnonzero(~np.isfinite(a))
    if len(bad):
        raise ValueError(f"{name}: expected finite values, found {len(bad)} NaN/inf (first at row {bad[0]})")


def _increasing(name: str, t: np.ndarray) -> None:
    _finite(name, t)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if len(bad):
        raise ValueError(f"{name}: expected strictly increasing values, row {bad[0] + 1} ({t[bad[0] + 1]:.6g}) "
                         f"does not exceed row {bad[0]} ({t[bad[0]]:.6g})")


def _weights(name: str, w, n: int) -> np.ndarray:
    w = _series(name, w, n)
    bad = np.flatnonzero(~(np.isfinite(w) & (w > 0)))
    if len(bad):
        raise ValueError(f"{name}: expected finite positive step durations, row {bad[0]} has {w[bad[0]]:.6g}")
    return w


def _confidence(p: float) -> float:
    if not 0 < p < 1:
        raise ValueError(f"confidence: expected a level in (0, 1), got {p}")
    return float(p)


def _student(p: float, dof: int) -> float:
    # lazy: scipy.stats costs a noticeable import for modules that only load this one
    from scipy.stats import t

    return float(t.ppf(0.5 * (1 + p), dof))


# ----------------------------------------------------------------------------------------
# building blocks


def step_weights(t, dt=None) -> np.ndarray:
    """Duration w_k of the step each row closes (the weights of (1)).

    Args:
        t: abscissa of the rows, strictly increasing.
        dt: step durations (a history's ``dt`` column); default w_k = t_k − t_{k−1}, the first row
            taking its successor's duration (its own step start is not in the rows).

    Returns:
        w, one positive value per row [units of t].
    """
    t = _series("t", t)
    _increasing("t", t)
    if dt is not None:
        return _weights("dt", dt, len(t))
    if len(t) < 2:
        raise ValueError(f"t: expected at least 2 rows to take step durations from, got {len(t)}")
    d = np.diff(t)
    return np.concatenate([d[:1], d])


def integrated_autocorrelation_time(y) -> float:
    """Integrated autocorrelation time of the rows, with Sokal's automatic window.

        τ_int = 1 + 2 Σ_{k=1}^{M} ρ_k,   M the smallest lag with M ≥ c τ_int(M), c = 5,

    ρ_k the sample autocorrelation at lag k (FFT). τ_int = 1 for iid rows, (1 + φ)/(1 − φ) for
    an AR(1) process; the variance of the row mean is s² τ_int / n. A constant series gives 1.
    The estimate has a relative error ≈ √(2(2M + 1)/n): it sizes the batches and is reported,
    the CI itself comes from the batch means.

    Args:
        y: the rows, finite.

    Returns:
        τ_int [rows].
    """
    y = _series("y", y)
    _finite("y", y)
    n = len(y)
    x = y - y.mean()
    if n < 2 or not np.any(x):
        return 1.0
    size = 1 << (2 * n - 1).bit_length()  # zero padding: a linear, not circular, correlation
    f = np.fft.rfft(x, size)
    acf = np.fft.irfft(f * np.conj(f), size)[:n]
    rho = acf / acf[0]
    taus = 2 * np.cumsum(rho) - 1
    m = np.flatnonzero(np.arange(n) >= SOKAL_C * taus)
    return float(taus[m[0]] if len(m) else taus[-1])


def mser_truncation(y, weights=None, *, min_fraction: float = 0.5) -> tuple[int, bool]:
    """MSER-5 truncation point: the rows to drop from the start so the rest has the smallest
    standard error of its mean (White 1997; White, Cobb & Spratt 2000).

    Rows are averaged in consecutive batches of 5 (weights summed, means weighted); over batches
    j ≥ d with weights V_j, means z_j and their weighted mean z̄_d,

        MSER(d) = Σ_{j≥d} V_j (z_j − z̄_d)² / (Σ_{j≥d} V_j)²,                                  (3)

    the squared standard error of z̄_d for weights in time (for equal weights Σ(z_j − z̄_d)²/(N − d)²,
    White's statistic). Dropping a batch pays off while its bias from the steady level exceeds
    about the batch noise, so the truncation lands where the transient has sunk into the noise.
    d is restricted to the first (1 − min_fraction) of the rows: near the end (3) rests on a few
    batches and its minimum is spurious.

    Args:
        y: the rows, finite.
        weights: step durations w_k; None for equal rows.
        min_fraction: fraction of the rows the window keeps at least, in (0, 1]; White: 1/2.

    Returns:
        (d, at_limit): rows to drop, and whether d is the largest allowed value (no steady level
        found within the allowed truncation).
    """
    y = _series("y", y)
    _finite("y", y)
    w = np.ones_like(y) if weights is None else _weights("weights", weights, len(y))
    if not 0 < min_fraction <= 1:
        raise ValueError(f"min_fraction: expected a fraction in (0, 1], got {min_fraction}")
    n = len(y)
    if n < MIN_ROWS:
        raise ValueError(f"y: expected at least {MIN_ROWS} rows to detect a steady window, got {n}")
    starts = np.arange(0, n, MSER_BATCH)
    v = np.add.reduceat(w, starts)
    z = np.add.reduceat(w * (y - y.mean()), starts) / v  # shifted: the sums below do not cancel digits
    # suffix sums over j >= d
    sv, sz, szz = (np.cumsum(a[::-1])[::-1] for a in (v, v * z, v * z * z))
    mser = np.maximum(szz - sz * sz / sv, 0.0) / sv ** 2
    d_max = int((1 - min_fraction) * n) // MSER_BATCH
    d = int(np.argmin(mser[:d_max + 1]))
    return d * MSER_BATCH, bool(d == d_max and d_max > 0)


# ----------------------------------------------------------------------------------------
# the three entry points


def steady_window(t, y, *, start: float | None = None, end: float | None = None, min_fraction: float = 0.5,
                  dt=None) -> tuple[int, int]:
    """Rows of the steady window as the half-open range (i0, i1): y[i0:i1].

    Declared: the rows with start < t ≤ end (a row closes the step ending at its t, so the row at
    t = start belongs to the step before the window); a missing bound is the series' own end.

    Detected (start None): on the n rows with t ≤ end, the window drops i0 = min(2 d, ⌊(1 − f) n⌋, n − 10)
    rows, d the MSER-5 truncation (3) weighted by the step durations and f = ``min_fraction``.
    Why twice: the minimum of (3) balances the remaining bias against the variance, so at d the
    transient still stands at about the noise of a 5-row batch and the bias it leaves in the mean
    is of the order of the standard error (measured on exponential transients of 3–20 noise levels
    decaying over 6–10 % of 300–3000 rows: CI coverage 0.26–0.92 instead of 0.95). At 2d an
    exponential transient has fallen from that noise level σ₅ to σ₅²/A (A its amplitude); the
    coverage measured 0.88–0.96 at the cost of at most d rows (0.85 where the transient lasts a
    third of the run and the cap stops the doubling).

    Args:
        t: abscissa of the rows, strictly increasing [units of t].
        y: the history column.
        start: declared start of the window [units of t]; None: detect it.
        end: declared end [units of t] (e.g. before the tool exits the workpiece); None: the last row.
        min_fraction: for detection, fraction of the rows up to ``end`` the window keeps at least.
        dt: step durations (the history's ``dt`` column), see :func:`step_weights`.

    Returns:
        (i0, i1) with at least 10 rows between them.

    Raises:
        ValueError: non-increasing or non-finite t, NaN in y where used, a window with too few rows.
    """
    i0, i1, _ = _window(t, y, start, end, min_fraction, dt)
    return i0, i1


def _window(t, y, start, end, min_fraction, dt):
    t, y = _series("t", t), _series("y", y)
    if len(t) != len(y):
        raise ValueError(f"t: expected {len(y)} values (one per row of y), got {len(t)}")
    _increasing("t", t)
    for name, v in (("start", start), ("end", end)):
        if v is not None and not math.isfinite(v):
            raise ValueError(f"{name}: expected a finite value [units of t], got {v}")
    if start is not None and end is not None and not end > start:
        raise ValueError(f"end: expected end > start = {start}, got {end}")
    i1 = len(t) if end is None else int(np.searchsorted(t, end, side="right"))
    if start is not None:
        i0 = int(np.searchsorted(t, start, side="right"))
        if i1 - i0 < MIN_ROWS:
            raise ValueError(f"start/end: expected at least {MIN_ROWS} rows with start < t <= end, "
                             f"the window ({start:.6g}, {t[-1] if end is None else end:.6g}] holds {max(i1 - i0, 0)}")
        _finite("y", y[i0:i1])
        return i0, i1, False
    if i1 < MIN_ROWS:
        raise ValueError(f"end: expected at least {MIN_ROWS} rows with t <= end to detect a window, got {i1}")
    d, at_limit = mser_truncation(y[:i1], step_weights(t, dt)[:i1], min_fraction=min_fraction)
    return min(MSER_SAFETY * d, int((1 - min_fraction) * i1), i1 - MIN_ROWS), i1, at_limit


def batch_means(y, *, weights=None, n_batches: int | None = None, confidence: float = 0.95) -> SteadyStats:
    """Mean, sample standard deviation and confidence interval (2) of the mean of correlated rows.

    With weights w_k (step durations) the mean is (1) and the standard deviation

        s² = Σ_k w_k (y_k − ȳ)² / (W − Σ_k w_k²/W)

    (reliability weights: the usual n − 1 for equal ones). Batches are contiguous runs of rows of
    equal count (sizes differ by at most one row); (2) takes their durations W_j into account.

    Batch count, unless given: each batch spans at least max(√n, 10 τ_int) rows (√n: consistent
    batch means; 10 τ_int: the batch means are nearly uncorrelated), and 5 ≤ B ≤ 30, i.e.

        B = clip(⌊n / max(√n, 10 max(τ_int, 1))⌋, 5, 30).

    A short series (n < 50 τ_int) still gets 5 batches; they are then shorter than asked and
    the CI is optimistic. A periodic signal (a segmented chip) has a small τ_int from its
    oscillating autocorrelation: choose ``n_batches`` so a batch spans several periods.

    Args:
        y: the rows (the window), finite.
        weights: step durations w_k of the rows [units of t]; None for equal rows.
        n_batches: batch count B, 2 ≤ B ≤ n; None: the rule above.
        confidence: level of the CI, in (0, 1).

    Returns:
        :class:`SteadyStats` with window "all" and no t0/t1.
    """
    y = _series("y", y)
    _finite("y", y)
    n = len(y)
    p = _confidence(confidence)
    w = np.ones(n) if weights is None else _weights("weights", weights, n)
    if n_batches is None and n < MIN_ROWS:
        raise ValueError(f"y: expected at least {MIN_ROWS} rows, got {n}")
    tau = integrated_autocorrelation_time(y)
    if n_batches is None:
        size = max(math.sqrt(n), BATCH_TAUS * max(tau, 1.0))
        n_batches = min(max(int(n // size), MIN_BATCHES), MAX_BATCHES)
    elif not (isinstance(n_batches, (int, np.integer)) and 2 <= n_batches <= n):
        raise ValueError(f"n_batches: expected an integer in [2, n = {n}], got {n_batches}")
    n_batches = int(n_batches)

    W = w.sum()
    mean = float(np.dot(w, y) / W)
    r = y - mean
    var = float(np.dot(w, r * r) / (W - np.dot(w, w) / W)) if n > 1 else 0.0
    bounds = np.arange(n_batches) * n // n_batches  # batch starts: equal counts, as np.array_split
    Wj = np.add.reduceat(w, bounds)
    mj = np.add.reduceat(w * r, bounds) / Wj  # batch means, shifted by the overall mean
    sem = math.sqrt(float(np.dot(Wj, mj * mj)) / ((n_batches - 1) * W))
    ci = _student(p, n_batches - 1) * sem
    n_eff = var / sem ** 2 if sem > 0 else float(n)
    return SteadyStats(mean=mean, std=math.sqrt(var), sem=sem, ci=ci, low=mean - ci, high=mean + ci, confidence=p,
                       n=n, n_batches=n_batches, batch_size=int(np.diff(np.append(bounds, n)).min()),
                       tau_int=tau, n_eff=float(n_eff))


def steady_stats(t, y, *, start: float | None = None, end: float | None = None, dt=None, min_fraction: float = 0.5,
                 n_batches: int | None = None, confidence: float = 0.95) -> SteadyStats:
    """Steady window (:func:`steady_window`) and its time-weighted batch-means statistics (:func:`batch_means`).

    Example: ``s = steady_stats(h["time"], h["F_tool_x"], dt=h["dt"])`` then quote
    ``f"{s.mean:.1f} ± {s.ci:.1f} N (95 %, t in [{s.t0:.3g}, {s.t1:.3g}] s)"``.

    Args:
        t: abscissa of the rows (time, tool travel), strictly increasing [units of t].
        y: the history column.
        start: declared window start [units of t]; None: detected (MSER-5).
        end: declared window end [units of t]; None: the last row.
        dt: step durations of the rows (the history's ``dt`` column); default from t (:func:`step_weights`).
        min_fraction: for detection, fraction of the rows up to ``end`` the window keeps at least.
        n_batches: batch count; None: the rule of :func:`batch_means`.
        confidence: level of the CI, in (0, 1).

    Returns:
        :class:`SteadyStats` with the window: rows (i0, i1), the averaged span (t0, t1] (t0 the start of
        the first row's step, t1 the last row's t), window "declared" or "mser", and at_limit.
    """
    i0, i1, at_limit = _window(t, y, start, end, min_fraction, dt)
    t = np.asarray(t, dtype=float)
    w = step_weights(t, dt)[i0:i1]
    s = batch_means(np.asarray(y, dtype=float)[i0:i1], weights=w, n_batches=n_batches, confidence=confidence)
    t1 = float(t[i1 - 1])
    return SteadyStats(**{**asdict(s), "t0": t1 - float(w.sum()), "t1": t1, "rows": (i0, i1),
                          "window": "mser" if start is None else "declared", "at_limit": at_limit})
