"""Parameter studies: what accuracy costs in time (``pfemx study``, ``pfemx.study``).

A study runs a scene over the full factorial of the values given to some of its dotted keys
(``--vary geometry.divisions=[8,8,1],[16,16,1] --vary formulation.type=u,u-p``, or the
``[study.vary]`` table). Keys that must change together (a mesh size and the time step and
Newton step bound that scale with it) are *linked* (``--link KEY1,KEY2``, ``study.link``):
their i-th values form one factor of the product instead of a factor each. It runs each
point serially in its own worker process (``pfemx run`` equivalent, never MPI inside a
worker), and tabulates per run the varied values, the sizes
(dofs, cells, particles), steps, the wall time split by phase, and each declared quantity of
interest q with its relative error against the reference value stated in the scene,

    e = |q − q_ref| / |q_ref|                                                  (1)

The Pareto front of (wall time, error) is marked: run i is on it when no run j has
t_j ≤ t_i and e_j ≤ e_i with one of them strict.

Everything but :func:`study` itself and the worker is a pure function over dicts and numpy
arrays (sweep expansion, hashing, quantity extraction, Pareto front) and imports no DOLFINx.
A run lives in ``<out>/runs/<hash>/`` with the hash taken over the resolved scene (its raw
TOML content without ``[study]``), so re-running a study reuses every finished run (one with
a ``summary.json``) unless ``cache=False``. The hash covers the scene only: after a code
change use ``--no-cache``.

Quantity kinds are small functions ``f(history, column, ...)`` registered by
:func:`quantity_kind`; their keyword parameters (annotated ``str`` or ``float``, required
when they have no default) are the keys the ``[[study.quantity]]`` table accepts.
"""

from __future__ import annotations

import csv
import hashlib
import inspect
import itertools
import json
import math
import os
import subprocess
import sys
import time
import tomllib
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .scene import Scene, SceneError, load_scene, register_section, scene_from_dict

__all__ = ["KINDS", "Quantity", "StudySpec", "StudyTable", "check_link", "expand_sweep", "pareto_front",
           "parse_study_table", "parse_vary_option", "quantity_kind", "resolve_runs", "scene_hash", "study", "to_toml"]

#: shorthands accepted for varied keys (the table and CSV use the full key)
ALIASES = {"formulation": "formulation.type", "mesh.divisions": "geometry.divisions"}

#: columns of the study table that a quantity's name must not shadow
FIXED_COLUMNS = ("run", "status", "cached", "dofs", "cells", "particles", "steps", "newton_iterations",
                 "cutbacks", "wall_time", "t_other", "process_wall", "pareto")


# ----------------------------------------------------------------------------------------
# quantities of interest: one small function per kind

#: kind name → function(history, **params) -> float
KINDS: dict[str, Callable[..., float]] = {}


def quantity_kind(fn: Callable[..., float]) -> Callable[..., float]:
    """Register ``fn`` as the quantity kind ``fn.__name__``; its keyword parameters are the kind's keys."""
    KINDS[fn.__name__] = fn
    return fn


def _column(h: dict[str, np.ndarray], name: str) -> np.ndarray:
    if name not in h:
        raise ValueError(f"no history column '{name}'; the runs have {sorted(h)}")
    return np.asarray(h[name], dtype=float)


def _increasing(h: dict[str, np.ndarray], over: str) -> np.ndarray:
    x = _column(h, over)
    if len(x) > 1 and not np.all(np.diff(x) > 0):
        raise ValueError(f"column '{over}' must increase strictly from row to row to serve as the abscissa")
    return x


@quantity_kind
def history_final(h: dict[str, np.ndarray], column: str, add: float = 0.0) -> float:
    """Value of ``column`` in the last converged step, plus ``add`` (e.g. a probe's initial
    coordinate, to turn its displacement into a position such as the Taylor bar's base radius)."""
    return float(_column(h, column)[-1] + add)


@quantity_kind
def history_max(h: dict[str, np.ndarray], column: str, add: float = 0.0) -> float:
    """Largest value of ``column`` over the run (NaN rows ignored), plus ``add`` (e.g. −θ₀ for
    the temperature rise ΔT_max [K], whose relative error is not diluted by θ₀)."""
    return float(np.nanmax(_column(h, column)) + add)


@quantity_kind
def history_min(h: dict[str, np.ndarray], column: str, add: float = 0.0) -> float:
    """Smallest value of ``column`` over the run (NaN rows ignored), plus ``add``."""
    return float(np.nanmin(_column(h, column)) + add)


@quantity_kind
def history_at(h: dict[str, np.ndarray], column: str, t: float, over: str = "time") -> float:
    """``column`` linearly interpolated at ``over`` = t (``over`` increasing; t within the rows)."""
    x, y = _increasing(h, over), _column(h, column)
    if not x[0] <= t <= x[-1]:
        raise ValueError(f"t = {t} lies outside the rows of '{over}', [{x[0]:.6g}, {x[-1]:.6g}]")
    return float(np.interp(t, x, y))


@quantity_kind
def history_mean(h: dict[str, np.ndarray], column: str, t0: float, t1: float, over: str = "time",
                 scale: float = 1.0) -> float:
    """Mean of ``column`` over the interval [t0, t1] of ``over`` (e.g. a force over the tool travel),
    times ``scale`` (e.g. 1/width [1/mm] for a force per unit width of a plane-strain slab).

        q̄ = scale/(t1 − t0) ∫_{t0}^{t1} q dx,

    trapezoidal on the rows, q linear between rows (exact for q linear in x)."""
    if not t1 > t0:
        raise ValueError(f"needs t1 > t0, got t0 = {t0}, t1 = {t1}")
    x, y = _increasing(h, over), _column(h, column)
    if t0 < x[0] or t1 > x[-1]:
        raise ValueError(f"[t0, t1] = [{t0}, {t1}] is not within the rows of '{over}', [{x[0]:.6g}, {x[-1]:.6g}]")
    inside = (x > t0) & (x < t1)
    xs = np.concatenate([[t0], x[inside], [t1]])
    ys = np.interp(xs, x, y)
    return float(scale * np.sum(0.5 * (ys[1:] + ys[:-1]) * np.diff(xs)) / (t1 - t0))


def _steady(h: dict[str, np.ndarray], column: str, over: str, start: float, end: float, confidence: float):
    """:func:`pfemx.stats.steady_stats` of a history column (±inf: the window bound is not declared;
    rows weighted by their step: the ``dt`` column over time, the gaps of ``over`` otherwise)."""
    from .stats import steady_stats

    x, y = _increasing(h, over), _column(h, column)
    dt = h["dt"] if over == "time" and "dt" in h else None
    return steady_stats(x, y, start=None if math.isinf(start) else start, end=None if math.isinf(end) else end,
                        dt=dt, confidence=confidence)


@quantity_kind
def steady_mean(h: dict[str, np.ndarray], column: str, over: str = "time", start: float = -math.inf,
                end: float = math.inf, scale: float = 1.0) -> float:
    """Mean of ``column`` over its steady window (start < ``over`` ≤ end where declared, else
    detected by MSER: :mod:`pfemx.stats`), step-duration weighted, times ``scale``."""
    return float(scale * _steady(h, column, over, start, end, 0.95).mean)


def steady_ci(h: dict[str, np.ndarray], column: str, over: str = "time", start: float = -math.inf,
              end: float = math.inf, scale: float = 1.0) -> float:
    """Half-width of the 95 % confidence interval of :func:`steady_mean` (batch means: it accounts
    for the correlation from step to step), times ``scale``."""
    return float(scale * _steady(h, column, over, start, end, 0.95).ci)


#: kinds whose value comes with a confidence interval: the study table gets a column ``<name>_ci``
INTERVALS: dict[str, Callable[..., float]] = {"steady_mean": steady_ci}


def _kind_params(kind: str) -> dict[str, tuple[str, object]]:
    """Keys of a kind: name → (type name 'str' | 'float', default or inspect.Parameter.empty)."""
    sig = inspect.signature(KINDS[kind])
    out = {}
    for name, p in list(sig.parameters.items())[1:]:
        ann = p.annotation if isinstance(p.annotation, str) else getattr(p.annotation, "__name__", "float")
        out[name] = (ann, p.default)
    return out


@dataclass(frozen=True)
class Quantity:
    """A declared quantity of interest: ``kind`` with its ``params``, reference value and its source."""

    name: str
    kind: str
    params: dict
    reference: float
    source: str
    key: str = "study.quantity"

    def value(self, history: dict[str, np.ndarray]) -> float:
        """The quantity in one run's history (NaN for an empty history)."""
        if not history or not len(next(iter(history.values()))):
            return math.nan
        try:
            return KINDS[self.kind](history, **self.params)
        except ValueError as err:
            raise SceneError(self.key, f"quantity '{self.name}' ({self.kind}): {err}") from None

    def error(self, q: float) -> float:
        """Relative error (1) against the reference."""
        return abs(q - self.reference) / abs(self.reference)


# ----------------------------------------------------------------------------------------
# the [study] table and --vary


@dataclass(frozen=True)
class StudySpec:
    """A validated ``[study]`` table: varied keys → values, quantities, the keys drawn as lines."""

    vary: dict[str, tuple] = field(default_factory=dict)
    quantities: tuple[Quantity, ...] = ()
    lines: tuple[str, ...] | None = None
    link: tuple[tuple[str, ...], ...] = ()


def _raise(key: str, message: str):
    raise SceneError(key, message)


def _canonical(key: str) -> str:
    return ALIASES.get(key, key)


def check_vary(d, key: str = "study.vary", fail=_raise, linked=frozenset()) -> dict[str, tuple]:
    """Validate a vary table (dotted key → non-empty list of distinct values); nested tables
    (``[study.vary] geometry.divisions = [...]`` in TOML) are flattened to dotted keys. A key in
    ``linked`` may repeat a value (its group's tuples must be distinct: :func:`check_link`)."""
    if not isinstance(d, dict):
        fail(key, f"expected a table of dotted scene keys → lists of values, got {d!r}")
    out: dict[str, tuple] = {}

    def walk(node: dict, prefix: str):
        for k, v in node.items():
            dotted = f"{prefix}.{k}" if prefix else str(k)
            if isinstance(v, dict):
                walk(v, dotted)
                continue
            full = f"{key}.{dotted}"
            if not dotted or any(not p.strip() for p in dotted.split(".")):
                fail(full, "expected a dotted scene key such as 'geometry.divisions'")
            canon = _canonical(dotted)
            if canon.split(".")[0] == "study":
                fail(full, "a study cannot vary its own [study] table")
            if canon in out:
                fail(full, f"'{canon}' is varied twice")
            if not isinstance(v, list) or not v:
                fail(full, f"expected a non-empty list of values, e.g. [0.5, 0.25], got {v!r}")
            seen = set()
            for x in v:
                s = json.dumps(x, sort_keys=True)
                if s in seen and canon not in linked:
                    fail(full, f"the value {x!r} appears twice")
                seen.add(s)
            out[canon] = tuple(v)

    walk(d, "")
    return out


def link_groups(v, key: str = "study.link", fail=_raise) -> tuple[tuple[str, ...], ...]:
    """The shape of a link entry: a list of keys (one group) or a list of such lists → canonical groups."""
    groups = [v] if isinstance(v, list) and all(isinstance(x, str) for x in v) else v
    if not isinstance(groups, list) or not groups or not all(
            isinstance(g, list) and len(g) >= 2 and all(isinstance(x, str) and x for x in g) for g in groups):
        fail(key, "expected a list of two or more varied keys, or a list of such lists, "
                  f"e.g. [\"geometry.divisions\", \"time.dt\"], got {v!r}")
    return tuple(tuple(_canonical(x) for x in g) for g in groups)


def check_link(groups: tuple[tuple[str, ...], ...], vary: dict[str, tuple], key: str = "study.link",
               fail=_raise) -> tuple[tuple[str, ...], ...]:
    """Validate linked groups against the sweep: every key varied, in one group only, the keys of
    a group given the same number of values, and no two runs of a group alike."""
    seen: dict[str, int] = {}
    for i, g in enumerate(groups):
        for k in g:
            if k not in vary:
                fail(key, f"'{k}' is linked but not varied; varied: {sorted(vary)}")
            if k in seen:
                fail(key, f"'{k}' is linked twice" + (" in one group" if seen[k] == i else ""))
            seen[k] = i
        sizes = {k: len(vary[k]) for k in g}
        if len(set(sizes.values())) > 1:
            fail(key, f"linked keys need as many values each; got {sizes}")
        tuples = [json.dumps([vary[k][j] for k in g], sort_keys=True) for j in range(len(vary[g[0]]))]
        if len(set(tuples)) < len(tuples):
            fail(key, f"two runs of the linked keys {list(g)} are alike")
    return groups


def _check_name(name, key: str, fail) -> str:
    if not isinstance(name, str) or not name.isidentifier():
        fail(key, f"expected a name made of letters, digits and _ (a CSV column), got {name!r}")
    if name in FIXED_COLUMNS or name.startswith(("t_", "pareto")):
        fail(key, f"'{name}' is a column of the study table already; choose another name")
    return name


def parse_quantity(d, key: str, fail=_raise) -> Quantity:
    """Validate one ``[[study.quantity]]`` table."""
    if not isinstance(d, dict):
        fail(key, f"expected a table, got {d!r}")
    kind = d.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        fail(f"{key}.kind", f"expected one of {sorted(KINDS)}, got {kind!r}")
    params = _kind_params(kind)
    allowed = {"name", "kind", "reference", "source"} | set(params)
    for k in d:
        if k not in allowed:
            fail(f"{key}.{k}", f"not a key of a '{kind}' quantity; expected one of {sorted(allowed)}")
    for k in ("name", "reference", "source"):
        if k not in d:
            fail(f"{key}.{k}", "is required but missing")
    name = _check_name(d["name"], f"{key}.name", fail)
    ref = d["reference"]
    if isinstance(ref, bool) or not isinstance(ref, (int, float)) or not math.isfinite(ref) or ref == 0:
        fail(f"{key}.reference", f"expected a finite non-zero number (the error is |q - ref|/|ref|), got {ref!r}")
    source = d["source"]
    if not isinstance(source, str) or not source.strip():
        fail(f"{key}.source", f"expected a string citing where the reference value comes from, got {source!r}")
    values = {}
    for p, (typ, default) in params.items():
        if p not in d:
            if default is inspect.Parameter.empty:
                fail(f"{key}.{p}", f"is required for a '{kind}' quantity but missing")
            continue
        v = d[p]
        if typ == "str" and (not isinstance(v, str) or not v):
            fail(f"{key}.{p}", f"expected a history column name, got {v!r}")
        if typ != "str" and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
            fail(f"{key}.{p}", f"expected a finite number, got {v!r}")
        values[p] = v if typ == "str" else float(v)
    return Quantity(name, kind, values, float(ref), source, key)


def _lines(v, key: str, fail) -> tuple[str, ...]:
    items = [v] if isinstance(v, str) else v
    if not isinstance(items, list) or not all(isinstance(x, str) and x for x in items):
        fail(key, f"expected a varied key or a list of them, got {v!r}")
    return tuple(_canonical(x) for x in items)


def parse_study_table(d, *, fail=_raise) -> StudySpec:
    """Validate a scene's ``[study]`` table (``fail(key, message)`` raises, with the line if known)."""
    key = "study"
    if not isinstance(d, dict):
        fail(key, f"expected a table, got {type(d).__name__}")
    for k in d:
        if k not in ("vary", "quantity", "lines", "link"):
            fail(f"{key}.{k}", "unknown key; expected one of ['lines', 'link', 'quantity', 'vary']")
    groups = link_groups(d["link"], f"{key}.link", fail) if "link" in d else ()
    vary = check_vary(d.get("vary", {}), f"{key}.vary", fail, linked={k for g in groups for k in g})
    link = check_link(groups, vary, f"{key}.link", fail)
    qs = d.get("quantity", [])
    if not isinstance(qs, list):
        fail(f"{key}.quantity", "expected an array of tables [[study.quantity]]")
    quantities = tuple(parse_quantity(q, f"{key}.quantity[{i}]", fail) for i, q in enumerate(qs))
    names = [q.name for q in quantities]
    for i, n in enumerate(names):
        if n in names[:i]:
            fail(f"{key}.quantity[{i}].name", f"the name '{n}' is used by another quantity")
    lines = _lines(d["lines"], f"{key}.lines", fail) if "lines" in d else None
    for k in lines or ():
        if vary and k not in vary:
            fail(f"{key}.lines", f"'{k}' is not a key of [study.vary]; varied: {sorted(vary)}")
    return StudySpec(vary, quantities, lines, link)


register_section("study", parse_study_table)  # [study] of a scene: Scene.study


def split_values(text: str) -> list[str]:
    """Split ``a,b,[1,2],"x,y"`` at the commas outside brackets, braces and quotes."""
    parts, depth, quote, cur = [], 0, None, []
    for c in text:
        if quote:
            quote = None if c == quote else quote
        elif c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        elif c == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(c)
    parts.append("".join(cur))
    return [p.strip() for p in parts]


def _toml_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word is a string, as for --set


def parse_vary_option(item: str) -> tuple[str, list]:
    """``KEY=V1,V2,...`` → (canonical key, values); each value is read as TOML (a bare word is a
    string), so ``'geometry.divisions=[16,16,1],[32,32,1]'`` gives two lists."""
    key, sep, values = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SceneError("--vary", f"expected KEY=V1,V2,..., got '{item}'")
    parts = split_values(values)
    if any(not p for p in parts):
        raise SceneError(f"--vary {key}", f"an empty value in '{values}'")
    return _canonical(key), [_toml_value(p) for p in parts]


def _factors(vary: dict[str, tuple | list], link=()) -> list[tuple[str, ...]]:
    """The factors of the product: a linked group (at its first key's place) or a single key."""
    group = {k: tuple(g) for g in link for k in g}
    factors: list[tuple[str, ...]] = []
    for k in vary:
        f = group.get(k, (k,))
        if f not in factors:
            factors.append(f)
    return factors


def expand_sweep(vary: dict[str, tuple | list], link=()) -> list[dict]:
    """Full factorial of the varied values, in the order the keys are given (the last key
    varies fastest); the keys of a ``link`` group take their i-th values together, as one
    factor. No varied key gives one run with no changes."""
    factors = _factors(vary, link)
    levels = [[tuple(vary[k][j] for k in f) for j in range(len(vary[f[0]]))] for f in factors]
    runs = []
    for combo in itertools.product(*levels):
        values = {k: v for f, t in zip(factors, combo, strict=True) for k, v in zip(f, t, strict=True)}
        runs.append({k: values[k] for k in vary})
    return runs


# ----------------------------------------------------------------------------------------
# resolved scenes, hashing, TOML text


def scene_hash(raw: dict) -> str:
    """Hash of a resolved scene: SHA-256 of its canonical JSON (keys sorted), without ``[study]``."""
    content = {k: v for k, v in raw.items() if k != "study"}
    text = json.dumps(content, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _toml_key(k: str) -> str:
    bare = k and all(c.isalnum() or c in "_-" for c in k) and k.isascii()
    return k if bare else json.dumps(k)


def _toml_scalar(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # JSON escapes are valid TOML basic-string escapes
    if isinstance(v, list):
        return "[" + ", ".join(_toml_scalar(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_scalar(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def to_toml(d: dict, prefix: tuple[str, ...] = ()) -> str:
    """TOML text of a TOML-shaped dict (``tomllib.loads(to_toml(d)) == d``): tables as headers,
    arrays of tables as ``[[...]]``, everything else inline."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict) or (isinstance(v, list) and v and all(isinstance(e, dict) for e in v)):
            tables.append((k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_scalar(v)}")
    for k, v in tables:
        path = prefix + (k,)
        header = ".".join(_toml_key(p) for p in path)
        for entry, brackets in ([(v, "[]")] if isinstance(v, dict) else [(e, "[[]]") for e in v]):
            half = len(brackets) // 2
            lines += ["", f"{brackets[:half]}{header}{brackets[half:]}", to_toml(entry, path)]
    return "\n".join(lines).strip("\n") + ("\n" if not prefix else "")


@dataclass(frozen=True)
class Run:
    """One point of the sweep: the varied values, the resolved scene (no ``[study]``), its hash."""

    values: dict
    scene: Scene
    hash: str


def resolve_runs(scene: Scene, vary: dict[str, tuple], origin: dict[str, str] | None = None,
                 link=()) -> list[Run]:
    """Apply every combination of the sweep to ``scene`` (validated again); a value that makes an
    invalid scene raises :class:`SceneError` naming the varied key, the value and the scene's message.

    Each value (each tuple of a linked group) is first tried alone, so a bad one is named even
    when other keys are varied too."""
    origin = origin or {}

    def apply(changes: dict) -> Scene:
        try:
            s = scene.replace(**changes)
        except SceneError as err:
            k = next(iter(changes)) if len(changes) == 1 else ", ".join(changes)
            where = origin.get(k, f"study.vary.{k}") if len(changes) == 1 else "study.vary"
            shown = changes[k] if len(changes) == 1 else changes
            raise SceneError(where, f"the value {shown!r} gives an invalid scene: {err}") from None
        raw = {k: v for k, v in s.raw.items() if k != "study"}
        return scene_from_dict(raw, source=s.source, base_dir=s.base_dir)

    for f in _factors(vary, link):
        for j in range(len(vary[f[0]])):
            apply({k: vary[k][j] for k in f})
    runs = []
    for combo in expand_sweep(vary, link):
        s = apply(combo) if combo else apply({})
        runs.append(Run(combo, s, scene_hash(s.raw)))
    return runs


# ----------------------------------------------------------------------------------------
# Pareto front


def pareto_front(*objectives) -> np.ndarray:
    """Mask of the non-dominated points when every objective is minimized.

    Point i is dominated when some j is ≤ in every objective and < in one; points with a
    non-finite objective are never on the front (and dominate nothing)."""
    P = np.column_stack([np.asarray(o, dtype=float) for o in objectives])
    ok = np.all(np.isfinite(P), axis=1)
    le = np.all(P[None, :, :] <= P[:, None, :], axis=2)  # le[i, j]: j ≤ i everywhere
    lt = np.any(P[None, :, :] < P[:, None, :], axis=2)
    dominated = np.any(le & lt & ok[None, :], axis=1)
    return ok & ~dominated


# ----------------------------------------------------------------------------------------
# running


def _worker(run_dir: str, base_dir: str) -> int:
    """Body of a study worker process: run ``run_dir/scene.toml`` serially into ``run_dir``."""
    from .scene import scene_from_text
    from .simulation import run

    path = Path(run_dir) / "scene.toml"
    scene = scene_from_text(path.read_text(), source=str(path), base_dir=base_dir)
    # the study cleared this entry and wrote its scene.toml: replacing a crashed attempt is intended
    return 0 if run(scene, run_dir, progress=True, overwrite=True).completed else 3


def _worker_env(jobs: int) -> dict:
    # a worker is a serial run: no MPI launcher variables, and no thread oversubscription
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PMI_", "PMIX_", "OMPI_", "HYDRA_", "MPIR_", "MPI_LOCAL"))}
    if jobs > 1:
        for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(k, "1")
    return env


def subprocess_runner(run_dir: Path, scene: Scene, jobs: int = 1) -> int:
    """Run one resolved scene in a fresh Python process (log in ``run_dir/log.txt``); its exit code."""
    code = "import sys; from pfemx.study import _worker; sys.exit(_worker(sys.argv[1], sys.argv[2]))"
    with open(run_dir / "log.txt", "w") as log:
        return subprocess.run([sys.executable, "-c", code, str(run_dir), scene.base_dir], stdout=log,
                              stderr=subprocess.STDOUT, env=_worker_env(jobs), check=False).returncode


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _read_history(path: Path) -> dict[str, np.ndarray]:
    from .io.history import read_history

    return read_history(path) if path.is_file() else {}


def _fmt(v) -> str:
    return v if isinstance(v, str) else json.dumps(v)


@dataclass
class StudyTable:
    """The study table: ``rows`` (dicts keyed by ``columns``), the files written, runs executed."""

    columns: list[str]
    rows: list[dict]
    csv: Path
    png: Path | None
    executed: int
    spec: StudySpec

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, column: str) -> np.ndarray:
        """One column over the runs (floats where they are numbers)."""
        values = [r.get(column) for r in self.rows]
        try:
            return np.array([np.nan if v is None or v == "" else v for v in values], dtype=float)
        except (TypeError, ValueError):
            return np.array(values, dtype=object)


def _merge(scene: Scene, vary: dict | None, quantities, lines, link=None) -> tuple[StudySpec, dict[str, str]]:
    base = scene.study if scene.study is not None else StudySpec()
    groups = link_groups(link, "link") if link else ()
    if vary:  # an explicit sweep replaces the scene's [study.vary] as a whole
        merged = check_vary({k: list(v) if isinstance(v, tuple) else v for k, v in vary.items()}, "vary",
                            linked={k for g in groups for k in g})
        origin = {k: f"--vary {k}" for k in merged}
        if not link:  # the scene's groups whose keys this sweep still varies
            groups = tuple(g for g in base.link if all(k in merged for k in g))
    else:
        merged, origin = dict(base.vary), {k: f"study.vary.{k}" for k in base.vary}
        groups = groups or base.link
    groups = check_link(groups, merged, "link" if link else "study.link")
    qs = base.quantities
    if quantities is not None:
        qs = tuple(parse_quantity(q, f"quantity[{i}]") if isinstance(q, dict) else q
                   for i, q in enumerate(quantities))
    if lines is not None:
        ls = _lines(lines, "lines", _raise)
        for k in ls:
            if k not in merged:
                raise SceneError("lines", f"'{k}' is not a varied key; varied: {sorted(merged)}")
    elif base.lines is not None:  # the scene's choice, for the keys this sweep varies
        ls = tuple(k for k in base.lines if k in merged)
    else:
        ls = ("formulation.type",) if "formulation.type" in merged else ()
    return StudySpec(merged, qs, ls, groups), origin


def study(scene: Scene | str | Path, vary: dict | None = None, out: str | Path = "results/study", *,
          quantities: list | None = None, lines=None, link=None, jobs: int | None = None, cache: bool = True,
          progress: bool = True, runner: Callable[[Path, Scene], int] | None = None) -> StudyTable:
    """Run a parameter study and write ``study.csv``, ``study.json`` and ``study.png`` into ``out``.

    Args:
        scene: a scene or a scene file; its ``[study]`` table (if any) gives the defaults.
        vary: dotted key → list of values (full factorial); when given, replaces ``[study.vary]``.
        link: varied keys that take their i-th values together (one group, or a list of groups);
            default: the scene's ``study.link`` groups whose keys are all varied.
        out: study folder; run i lives in ``out/runs/<hash>/``.
        quantities: ``[[study.quantity]]``-shaped dicts replacing the scene's.
        lines: varied key(s) drawn as one line each in the PNG (default ``formulation.type``).
        jobs: worker processes at once (default: min(cores, runs to execute)).
        cache: reuse finished runs (``summary.json`` present) of the same resolved scene.
        progress: print the plan (runs, cached, workers) and a line as each run ends (exit code,
            wall time).
        runner: ``runner(run_dir, scene) -> exit code`` (default: a fresh ``pfemx run`` process).

    Returns:
        :class:`StudyTable`, one row per run in sweep order.
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    spec, origin = _merge(scene, vary, quantities, lines, link)
    runs = resolve_runs(scene, spec.vary, origin, spec.link)
    out = Path(out)
    pending: dict[str, Run] = {}
    for r in runs:
        d = out / "runs" / r.hash
        if cache and (d / "summary.json").is_file():
            from .io.rundir import check_results

            why = check_results(d)
            if why is None:
                continue
            # a corrupt entry (killed mid-write, a half-copied folder) is computed again
            warnings.warn(f"pfemx study: cached run {r.hash} is not whole ({why}): running it again", stacklevel=2)
        text = to_toml(r.scene.raw)
        if tomllib.loads(text) != r.scene.raw:  # the worker must run exactly what is hashed
            raise RuntimeError(f"run {r.hash}: the scene does not survive the TOML round trip")
        pending.setdefault(r.hash, r)
    jobs = max(1, min(jobs or _cores(), len(pending) or 1))
    say = (lambda m: print(m, flush=True)) if progress else (lambda m: None)
    say(f"pfemx study: {len(runs)} runs ({len(runs) - sum(r.hash in pending for r in runs)} cached), "
        f"{len(pending)} to execute on {jobs} worker(s); results in {out}")

    def execute(item):
        i, r = item
        d = out / "runs" / r.hash
        d.mkdir(parents=True, exist_ok=True)
        for f in ("summary.json", "history.csv", "study_run.json"):
            (d / f).unlink(missing_ok=True)  # a crashed run leaves nothing that looks finished
        (d / "scene.toml").write_text(to_toml(r.scene.raw))
        t0 = time.perf_counter()
        rc = (runner or (lambda d_, s_: subprocess_runner(d_, s_, jobs)))(d, r.scene)
        wall = time.perf_counter() - t0
        if (d / "summary.json").is_file():
            (d / "study_run.json").write_text(json.dumps({"exit_code": rc, "process_wall": wall}))
        say(f"  [{i + 1}/{len(pending)}] {r.hash} {_label(r.values)}: exit {rc}, {wall:.2f} s")
        return rc

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(execute, enumerate(pending.values())))
    table = _table(runs, spec, out, executed={h for h in pending})
    return table


def _label(values: dict) -> str:
    return ", ".join(f"{k}={_fmt(v)}" for k, v in values.items()) or "(base scene)"


def _table(runs: list[Run], spec: StudySpec, out: Path, executed: set[str]) -> StudyTable:
    rows, phases = [], []
    for r in runs:
        d = out / "runs" / r.hash
        row = {"run": r.hash, **{k: _fmt(v) for k, v in r.values.items()}}
        summary = json.loads((d / "summary.json").read_text()) if (d / "summary.json").is_file() else None
        extra = json.loads((d / "study_run.json").read_text()) if (d / "study_run.json").is_file() else {}
        row["status"] = summary["status"] if summary else "crashed"
        row["cached"] = r.hash not in executed
        if summary:
            for k in ("dofs", "cells", "particles", "steps", "newton_iterations", "cutbacks", "wall_time"):
                row[k] = summary.get(k)
            for p, t in summary.get("wall_time_phases", {}).items():
                row[f"t_{p}"] = t
                if p not in phases:
                    phases.append(p)
            row["t_other"] = summary["wall_time"] - sum(summary.get("wall_time_phases", {}).values())
        row["process_wall"] = extra.get("process_wall")
        # a run at a limit load holds its answer (the limit) in its history, as a completed one does
        history = _read_history(d / "history.csv") if row["status"] in ("completed", "limit reached") else {}
        for q in spec.quantities:
            v = q.value(history) if history else math.nan
            row[q.name], row[f"{q.name}_error"] = v, q.error(v)
            if q.kind in INTERVALS:
                row[f"{q.name}_ci"] = INTERVALS[q.kind](history, **q.params) if history else math.nan
        rows.append(row)
    wall = [r.get("wall_time") if r.get("wall_time") is not None else math.nan for r in rows]
    errors = [[r[f"{q.name}_error"] for r in rows] for q in spec.quantities]
    if errors:
        front = pareto_front(wall, *errors)
        for r, f in zip(rows, front, strict=True):
            r["pareto"] = bool(f)
        if len(errors) > 1:
            for q, e in zip(spec.quantities, errors, strict=True):
                for r, f in zip(rows, pareto_front(wall, e), strict=True):
                    r[f"pareto_{q.name}"] = bool(f)
    columns = (["run", *spec.vary, "status", "cached", "dofs", "cells", "particles", "steps", "newton_iterations",
                "cutbacks", "wall_time", *(f"t_{p}" for p in phases), "t_other", "process_wall"]
               + [c for q in spec.quantities
                  for c in (q.name, f"{q.name}_error", *([f"{q.name}_ci"] if q.kind in INTERVALS else []))]
               + (["pareto"] if errors else [])
               + ([f"pareto_{q.name}" for q in spec.quantities] if len(errors) > 1 else []))
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "study.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow(["" if r.get(c) is None else (repr(r[c]) if isinstance(r[c], float) else r[c])
                        for c in columns])
    (out / "study.json").write_text(json.dumps({
        "vary": {k: list(v) for k, v in spec.vary.items()}, "link": [list(g) for g in spec.link],
        "lines": list(spec.lines or ()),
        "quantities": [{"name": q.name, "kind": q.kind, **q.params, "reference": q.reference, "source": q.source}
                       for q in spec.quantities],
        "runs": len(rows), "executed": len(executed)}, indent=2))
    png = plot_study(rows, spec, out / "study.png") if spec.quantities else None
    return StudyTable(columns, rows, out / "study.csv", png, len(executed), spec)


def _minor_label(v: float, _pos=None) -> str:
    return f"{v:g}" if v > 0 and round(v / 10 ** math.floor(math.log10(v))) in (2, 5) else ""


def plot_study(rows: list[dict], spec: StudySpec, path: Path, title: str | None = None) -> Path:
    """Error against wall time (log–log), one panel per quantity, one line per value of the
    ``lines`` keys; the Pareto front of each panel drawn as a dashed staircase with rings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    qs = spec.quantities
    fig, axes = plt.subplots(1, len(qs), figsize=(5.6 * len(qs), 4.2), dpi=100, squeeze=False)
    # a linked group is labelled by its first key (the others follow from it)
    followers = {k for g in spec.link for k in g[1:]}
    others = [k for k in spec.vary if k not in (spec.lines or ()) and k not in followers]
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(", ".join(str(r[k]) for k in spec.lines or ()) or "runs", []).append(r)
    for ax, q in zip(axes[0], qs, strict=True):
        def ok(r, err=f"{q.name}_error"):  # log axes: only runs with a time and a non-zero error
            return r.get("wall_time") is not None and r[err] > 0
        labelled: list[tuple[float, float]] = []
        for label, rs in groups.items():
            rs = sorted((r for r in rs if ok(r)), key=lambda r: r["wall_time"])
            if not rs:
                continue
            t, e = [r["wall_time"] for r in rs], [r[f"{q.name}_error"] for r in rs]
            ax.loglog(t, e, "o-", ms=4, label=label)
            for r, x, y in zip(rs, t, e, strict=True):
                # label each point by the values of the other keys, once per spot (coinciding lines)
                if others and len(rows) <= 40 and all(abs(math.log10(x / a)) > 0.25 or abs(math.log10(y / b)) > 0.08
                                                      for a, b in labelled):
                    labelled.append((x, y))
                    ax.annotate(" ".join(str(r[k]).replace(", ", ",") for k in others), (x, y), fontsize=6,
                                alpha=0.8, xytext=(3, 3), textcoords="offset points")
        key = f"pareto_{q.name}" if len(qs) > 1 else "pareto"
        front = sorted((r for r in rows if r.get(key) and ok(r)), key=lambda r: r["wall_time"])
        if front:
            t, e = [r["wall_time"] for r in front], [r[f"{q.name}_error"] for r in front]
            ax.step(t, e, "k--", where="post", lw=0.8, label="Pareto front")
            ax.loglog(t, e, "o", ms=9, mfc="none", mec="k")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(FuncFormatter(_minor_label))  # less than a decade still gets labels
        ax.set_xlabel("wall time of the run [s]")
        ax.set_ylabel(f"|{q.name} − ref| / |ref|")
        ax.set_title(f"{q.name}: ref {q.reference:g}", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
