"""Steady-state statistics (pfemx/stats.py) on synthetic signals whose mean and correlation are known.

AR(1) rows y_k = μ + φ (y_{k−1} − μ) + ε_k, ε_k ~ N(0, σ²), started from the stationary law, have
τ_int = (1 + φ)/(1 − φ) and the asymptotic standard error of the row mean σ/((1 − φ)√n). Every
random test draws many seeded realizations at once and asserts a rate, not a single lucky draw.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.signal import lfilter
from scipy.stats import t as student

from pfemx.stats import (
    SteadyStats,
    batch_means,
    integrated_autocorrelation_time,
    mser_truncation,
    steady_stats,
    steady_window,
    step_weights,
)

# tier (tests/conftest.py): no DOLFINx model is built, no scene is run
pytestmark = pytest.mark.unit


def ar1(seed: int, realizations: int, n: int, phi: float, sigma: float = 1.0) -> np.ndarray:
    """Zero-mean AR(1) rows, one realization per row of the result, stationary from the first row."""
    rng = np.random.default_rng(seed)
    e = sigma * rng.standard_normal((realizations, n))
    x0 = sigma / np.sqrt(1 - phi ** 2) * rng.standard_normal(realizations)
    y, _ = lfilter([1.0], [1.0, -phi], e, axis=1, zi=phi * x0[:, None])
    return y


def test_ar1_ci_covers_the_mean_where_the_iid_one_does_not():
    phi, n, mu, R = 0.9, 2000, 5.0, 200
    Y = mu + ar1(1, R, n, phi)
    stats = [batch_means(y) for y in Y]
    covered = np.mean([s.low <= mu <= s.high for s in stats])
    # the iid interval s/√n · t_{n−1} ignores the correlation: too narrow by √τ_int ≈ 4.4
    half = student.ppf(0.975, n - 1) * Y.std(axis=1, ddof=1) / np.sqrt(n)
    naive = np.mean(np.abs(Y.mean(axis=1) - mu) <= half)
    assert 0.90 <= covered <= 0.99, f"batch-means 95 % CI covered the mean in {covered:.3f} of {R} realizations"
    assert naive < 0.85, f"the iid CI covered in {naive:.3f}: the signal is not correlated enough to tell"
    # the batches follow the rule: 5..30 of them, each longer than 10 estimated τ_int unless 5 are too long
    for s in stats:
        assert 5 <= s.n_batches <= 30 and s.n == n
        assert s.batch_size >= min(10 * s.tau_int, n / 5) - 1
    tau = np.median([s.tau_int for s in stats])
    assert tau == pytest.approx((1 + phi) / (1 - phi), rel=0.2)  # Sokal: biased low by ~10 % at n = 100 τ


def test_sem_matches_the_analytic_one_on_long_series():
    phi, n = 0.9, 30_000
    exact = 1.0 / ((1 - phi) * np.sqrt(n))  # σ/((1 − φ)√n), σ = 1
    stats = [batch_means(y) for y in ar1(2, 16, n, phi)]
    ratio = np.array([s.sem for s in stats]) / exact
    assert np.median(np.abs(ratio - 1)) < 0.25, f"sem/exact = {np.round(ratio, 3)}"
    # the mean of sem² is the estimator's target: within 10 % (its spread over 16 series is ~5 %)
    assert np.sqrt(np.mean(ratio ** 2)) == pytest.approx(1.0, abs=0.10)
    assert np.median([s.tau_int for s in stats]) == pytest.approx(19.0, rel=0.10)
    # n_eff = (std/sem)² is n/τ_int of the batch means
    assert np.median([s.n_eff for s in stats]) == pytest.approx(n / 19.0, rel=0.25)


def test_transient_is_cut_where_it_has_sunk_below_the_noise():
    n, level, R = 1000, 100.0, 100
    k = np.arange(n)
    t = 0.01 * (k + 1)
    transient = 20.0 * np.exp(-k / 60.0)  # 20 noise levels, decays over 6 % of the run
    noise = ar1(3, R, n, 0.5, sigma=np.sqrt(1 - 0.5 ** 2))  # marginal std 1
    stats = [steady_stats(t, level + transient + e) for e in noise]
    i0 = np.array([s.rows[0] for s in stats])
    assert np.all(transient[i0] < 1.0), f"window starts with the transient at {transient[i0].max():.2f} noise levels"
    assert all(s.window == "mser" and not s.at_limit and s.rows[1] == n for s in stats)
    assert np.all(i0 <= n // 2)
    covered = np.mean([s.low <= level <= s.high for s in stats])
    assert covered >= 0.88, f"CI after the detected truncation covered the level in {covered:.2f}"
    # without the transient nothing needs cutting: the window keeps most of the run
    assert np.median([steady_window(t, level + e)[0] for e in noise[:20]]) < 0.1 * n


def test_a_drift_is_flagged():
    t = np.arange(1.0, 401.0)
    y = 0.05 * t + ar1(4, 1, 400, 0.0)[0]  # a trend 20 noise levels over the run: no steady level
    s = steady_stats(t, y)
    assert s.at_limit and s.rows[0] == 200


def test_declared_window_is_honoured_exactly():
    rng = np.random.default_rng(5)
    dt = rng.uniform(0.5, 2.0, 300)
    t = np.cumsum(dt)
    y = rng.standard_normal(300)
    start, end = t[40] + 0.1, t[250] - 0.1  # rows 41..249 have start < t ≤ end
    assert steady_window(t, y, start=start, end=end) == (41, 250)
    s = steady_stats(t, y, start=start, end=end, dt=dt)
    ref = batch_means(y[41:250], weights=dt[41:250])
    assert (s.mean, s.sem, s.ci, s.n, s.n_batches) == (ref.mean, ref.sem, ref.ci, ref.n, ref.n_batches)
    assert s.window == "declared" and s.rows == (41, 250) and not s.at_limit
    assert s.t0 == pytest.approx(t[40]) and s.t1 == t[249]  # the averaged span: the steps of the rows
    # a bound on a row: that row's step ends at start, so it lies before the window
    assert steady_window(t, y, start=t[40], end=t[250]) == (41, 251)
    # only end declared: the start is detected among the rows up to end
    assert steady_window(t, y, end=t[199])[1] == 200
    s7 = steady_stats(t, y, start=t[40], n_batches=7)
    assert s7.n_batches == 7 and s7.batch_size == (300 - 41) // 7
    assert s7.ci == pytest.approx(student.ppf(0.975, 6) * s7.sem, rel=1e-12)  # Student, B − 1 dof
    assert (s7.low, s7.high) == (s7.mean - s7.ci, s7.mean + s7.ci)


def test_time_weighting_gives_the_time_average_of_a_step_signal():
    # a force held at 1 for t in (0, 2], then at 3 for t in (2, 5] (left-continuous: a row closes its step),
    # sampled by steps of uneven length whose ends include the jump at t = 2
    rng = np.random.default_rng(6)
    t = np.sort(np.concatenate([rng.uniform(0, 2, 17), rng.uniform(2, 5, 60), [2.0, 5.0]]))
    dt = np.diff(t, prepend=0.0)
    y = np.where(t <= 2.0, 1.0, 3.0)
    s = steady_stats(t, y, start=0.0, end=5.0, dt=dt)
    assert s.mean == pytest.approx((1 * 2 + 3 * 3) / 5, rel=1e-13)
    assert (s.t0, s.t1) == (pytest.approx(0.0, abs=1e-12), 5.0)
    assert abs(y.mean() - s.mean) > 0.05  # the row average differs: the weighting is what the test sees
    # within the window the default weights (t_k − t_{k−1}) are the same as the dt column's
    assert steady_stats(t, y, start=1.0, end=4.0).mean == steady_stats(t, y, start=1.0, end=4.0, dt=dt).mean
    assert np.array_equal(step_weights(t)[1:], dt[1:]) and step_weights(t)[0] == dt[1]
    # a cutback splitting steps into halves with the same values leaves the time average as it was
    half = np.repeat(dt / 2, 2)
    assert batch_means(np.repeat(y, 2), weights=half).mean == pytest.approx(s.mean, rel=1e-13)


def test_constant_signal_and_json():
    s = steady_stats(np.arange(1.0, 51.0), np.full(50, 7.0))
    assert (s.mean, s.std, s.sem, s.ci, s.tau_int) == (7.0, 0.0, 0.0, 0.0, 1.0)
    d = json.loads(json.dumps(s.as_dict(), allow_nan=False))
    assert d["rows"] == list(s.rows) and d["window"] == "mser" and set(d) == set(SteadyStats.__dataclass_fields__)


@pytest.mark.parametrize("call, name", [
    (lambda t, y: steady_stats(t[::-1], y), "t:"),
    (lambda t, y: steady_stats(t, np.where(t == 17, np.nan, y)), "y:"),
    (lambda t, y: steady_stats(t, np.where(t == 90, np.nan, y), start=40.0, end=60.0), None),  # NaN outside: fine
    (lambda t, y: steady_stats(t, np.where(t == 50, np.nan, y), start=40.0, end=60.0), "y:"),
    (lambda t, y: steady_stats(t[:-1], y), "t:"),
    (lambda t, y: steady_stats(t, y, start=40.0, end=45.0), "start/end:"),
    (lambda t, y: steady_stats(t, y, start=60.0, end=40.0), "end:"),
    (lambda t, y: steady_stats(t, y, start=float("nan")), "start:"),
    (lambda t, y: steady_stats(t, y, end=5.0), "end:"),
    (lambda t, y: steady_stats(t, y, dt=-np.ones_like(t)), "dt:"),
    (lambda t, y: steady_stats(t, y, confidence=95), "confidence:"),
    (lambda t, y: steady_stats(t, y, min_fraction=0.0), "min_fraction:"),
    (lambda t, y: batch_means(y, n_batches=1), "n_batches:"),
    (lambda t, y: batch_means(y, weights=np.ones(3)), "weights:"),
    (lambda t, y: batch_means(y[:5]), "y:"),
    (lambda t, y: mser_truncation(y.reshape(10, 10)), "y:"),
    (lambda t, y: integrated_autocorrelation_time([1.0, np.inf]), "y:"),
])
def test_bad_input_names_the_argument(call, name):
    t = np.arange(1.0, 101.0)
    y = np.random.default_rng(7).standard_normal(100)
    if name is None:
        call(t, y)
        return
    with pytest.raises(ValueError) as err:
        call(t, y)
    msg = str(err.value)
    assert msg.startswith(name) and "expected" in msg and "\n" not in msg, msg


def test_study_quantity_steady_mean_and_its_interval():
    """The study kind on a history dict: a known level after a transient, on cut-back steps."""
    from pfemx.study import INTERVALS, KINDS

    rng = np.random.default_rng(7)
    dt = np.where(np.arange(400) % 7 == 3, 0.25, 1.0)  # some steps cut back
    t = np.cumsum(dt)
    y = 100.0 + 80.0 * np.exp(-t / 15.0) + rng.normal(0.0, 2.0, len(t))
    h = {"time": t, "dt": dt, "F": y}
    mean = KINDS["steady_mean"](h, column="F", scale=0.5)
    ci = INTERVALS["steady_mean"](h, column="F", scale=0.5)
    assert 0 < ci < 1.0 and abs(mean - 50.0) < max(ci, 0.3)
    declared = KINDS["steady_mean"](h, column="F", start=float(t[200]))
    w = dt[201:]
    assert declared == pytest.approx(np.sum(w * y[201:]) / w.sum(), rel=1e-12)
