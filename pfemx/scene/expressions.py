"""Scalar functions of time (and reference position) given in a scene.

A value in a scene may be a number, a formula string such as ``"0.5*t"`` or
``"1e-3*sin(2*pi*t)*x"``, or a table ``{t = [...], value = [...]}`` interpolated
piecewise linearly (held constant outside). Formulas are parsed once with :mod:`ast`
against a whitelist, so a typo fails when the scene is loaded, not mid-run.

Safety: every number literal of a formula becomes a numpy float64 bound to a name (no Python
int is ever created, and the compiler folds no constant), and ``t`` is a float64 too. So
``9**9**9`` overflows to ``inf`` at once instead of building a 370-million-digit integer, and
``1/0`` or ``log(-1)`` give ``inf``/``nan`` instead of raising: evaluation cannot hang or
crash, and :func:`first_nonfinite` reports where a formula leaves the finite numbers.
"""

from __future__ import annotations

import ast
import copy
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["ScalarFunction", "first_nonfinite", "parse_scalar_function"]

_FUNCS: dict[str, Callable] = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
    "sqrt": np.sqrt, "abs": np.abs, "tanh": np.tanh, "arctan": np.arctan,
    "minimum": np.minimum, "maximum": np.maximum, "where": np.where, "heaviside": np.heaviside,
    "min": np.minimum, "max": np.maximum,
}
#: number of arguments of each function: np.where(t) or np.sqrt(t, t, t) would fail (or mean
#: something else) only when evaluated
_ARITY = {name: 1 for name in ("sin", "cos", "tan", "exp", "log", "sqrt", "abs", "tanh", "arctan")}
_ARITY |= {"minimum": 2, "maximum": 2, "min": 2, "max": 2, "heaviside": 2, "where": 3}
_CONSTS = {"pi": np.float64(np.pi), "e": np.float64(np.e)}
_NODES = (
    ast.Expression, ast.BinOp, ast.UnaryOp, ast.Call, ast.Name, ast.Load, ast.Constant,
    ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub, ast.UAdd, ast.Mod,
    ast.Compare, ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.IfExp,
)
#: longest formula accepted [characters]: bounds the parse and the evaluation
MAX_FORMULA_LENGTH = 2000


@dataclass(frozen=True)
class ScalarFunction:
    """f(t, x, y, z): a number, a formula or a table; ``x, y, z`` are reference coordinates [mm]."""

    text: str
    constant: float | None = None
    table: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    uses_space: bool = False
    _code: object = field(default=None, compare=False, repr=False)
    _literals: dict = field(default_factory=dict, compare=False, repr=False)
    _grid_code: object = field(default=None, compare=False, repr=False)  # for arrays of times (first_nonfinite)

    def __call__(self, t: float, x=None) -> np.ndarray | float:
        """Evaluate at time ``t`` [s]; ``x`` is ``(3, n)`` when the formula uses space.

        A formula is evaluated in float64 with numpy's floating-point errors silenced: a
        division by zero or an overflow gives ``inf``/``nan`` (see :func:`first_nonfinite`).
        """
        if self.constant is not None:
            value = self.constant
        elif self.table is not None:
            value = float(np.interp(t, self.table[0], self.table[1]))
        else:
            names = dict(_CONSTS, **self._literals, t=np.float64(t))
            if x is not None:
                x = np.asarray(x, dtype=float)
                names.update(x=x[0], y=x[1], z=x[2])
            elif self.uses_space:
                raise ValueError(f"'{self.text}' depends on x, y, z: give the points")
            with np.errstate(all="ignore"):
                value = eval(self._code, {"__builtins__": {}, **_FUNCS}, names)
        if x is not None:
            return np.broadcast_to(np.asarray(value, dtype=float), (x.shape[1],)).copy()
        return float(value)


def first_nonfinite(fn: ScalarFunction, times, points=None) -> tuple[float, np.ndarray | None] | None:
    """The first sample ``(t, point)`` where ``fn`` is not finite (``point`` a 3-vector, or ``None``
    without points), or ``None`` when every sample is finite.

    Args:
        fn: the function to sample.
        times: sample times [s], increasing.
        points: ``(3, n)`` sample points [mm], for a function of space.

    Raises:
        ValueError: the formula cannot be evaluated as the run evaluates it, e.g. ``a if x > 0 else b``
            on arrays of points (it needs ``where(x > 0, a, b)``).
    """
    times = np.asarray(times, dtype=float)
    points = None if points is None else np.asarray(points, dtype=float)
    # as the run evaluates it (a time at once) at up to 65 of the times: what raises there raises mid-run
    for t in times[np.unique(np.linspace(0, len(times) - 1, min(len(times), 65)).astype(int))]:
        try:
            fn(float(t), points) if points is not None else fn(float(t))
        except (ValueError, TypeError, ArithmeticError) as err:
            hint = " (on points, a condition needs where(cond, a, b), not 'a if cond else b')" \
                if "truth value" in str(err) and points is not None else ""
            raise ValueError(f"formula '{fn.text}' cannot be evaluated at t = {float(t):g} s: {err}{hint}") from None
    values = _on_grid(fn, times, points)
    bad = ~np.isfinite(values)
    if not bad.any():
        return None
    i, j = np.unravel_index(int(np.argmax(bad)), bad.shape)  # row-major: the first time, then its first point
    return float(times[i]), (None if points is None else points[:, j])


def _on_grid(fn: ScalarFunction, times: np.ndarray, points: np.ndarray | None) -> np.ndarray:
    """``fn`` at every (time, point) at once: shape ``(len(times), n)`` (n = 1 without points)."""
    n = 1 if points is None else points.shape[1]
    if fn.constant is not None or fn.table is not None:
        return np.broadcast_to(np.array([fn(t) for t in times])[:, None], (len(times), n))
    names = dict(_CONSTS, **fn._literals, t=times[:, None])  # t a column against the points as a row
    if points is not None:
        names.update(x=points[0][None, :], y=points[1][None, :], z=points[2][None, :])
    with np.errstate(all="ignore"):
        value = eval(fn._grid_code, {"__builtins__": {}, **_FUNCS, "_and": np.logical_and}, names)
    return np.broadcast_to(np.asarray(value, dtype=float), (len(times), n))


class _OnArrays(ast.NodeTransformer):
    """The same formula for arrays of times: ``a if c else b`` → ``where(c, a, b)`` and ``a < b < c``
    → ``_and(a < b, b < c)`` (Python's ``if`` and chained comparisons need one truth value)."""

    def visit_IfExp(self, node):
        self.generic_visit(node)
        call = ast.Call(func=ast.Name(id="where", ctx=ast.Load()), args=[node.test, node.body, node.orelse],
                        keywords=[])
        return ast.copy_location(call, node)

    def visit_Compare(self, node):
        self.generic_visit(node)
        if len(node.ops) == 1:
            return node
        left, parts = node.left, []
        for op, right in zip(node.ops, node.comparators, strict=True):
            parts.append(ast.Compare(left=left, ops=[op], comparators=[right]))
            left = right
        out = parts[0]
        for p in parts[1:]:
            out = ast.Call(func=ast.Name(id="_and", ctx=ast.Load()), args=[out, p], keywords=[])
        return ast.copy_location(out, node)


def _number(a, what: str) -> float:
    """A finite float from a TOML number (``inf``, ``nan`` and a 400-digit integer are refused)."""
    try:
        f = float(a)
    except OverflowError:
        raise ValueError(f"expected {what} within the floating-point range, got an integer of "
                         f"{len(str(abs(a)))} digits") from None
    if not math.isfinite(f):
        raise ValueError(f"expected {what}, got {a!r}")
    return f


def parse_scalar_function(value, *, allow_space: bool, key: str) -> ScalarFunction:
    """Turn a scene value into a :class:`ScalarFunction`; raises ``ValueError`` naming what is wrong."""
    # TRY004 (TypeError for a failed type check) does not fit here: a scene value or formula node
    # of the wrong kind is a bad value of the scene, and the scene reader (_Reader.function) turns
    # the ValueError into a SceneError; a TypeError would escape it
    if isinstance(value, bool):
        raise ValueError(f"expected a number, a formula string or a table, got the boolean {value}")  # noqa: TRY004
    if isinstance(value, (int, float)):
        return ScalarFunction(text=repr(value), constant=_number(value, "a finite number"))
    if isinstance(value, dict):
        if set(value) != {"t", "value"}:
            raise ValueError(f"a table needs exactly the keys 't' and 'value', got {sorted(value)}")
        t, v = value["t"], value["value"]
        if not (isinstance(t, list) and isinstance(v, list) and len(t) == len(v) >= 1):
            raise ValueError("a table needs lists 't' and 'value' of equal, non-zero length")
        if any(not isinstance(a, (int, float)) or isinstance(a, bool) for a in t + v):
            raise ValueError("table entries must be numbers")
        t, v = [_number(a, "finite table entries") for a in t], [_number(a, "finite table entries") for a in v]
        if any(b <= a for a, b in itertools.pairwise(t)):
            raise ValueError(f"table times must increase strictly, got {t}")
        return ScalarFunction(text=str(value), table=(tuple(t), tuple(v)))
    if not isinstance(value, str):
        raise ValueError(f"expected a number, a formula string or a table, got {type(value).__name__}")  # noqa: TRY004
    if len(value) > MAX_FORMULA_LENGTH:
        raise ValueError(f"formula of {len(value)} characters; at most {MAX_FORMULA_LENGTH} are accepted")
    try:
        tree = ast.parse(value, mode="eval")
    except SyntaxError as err:
        raise ValueError(f"formula '{value}' does not parse: {err.msg}") from None
    except (RecursionError, MemoryError):
        raise ValueError(f"formula '{value}' is nested too deeply to parse") from None
    allowed = {"t"} | set(_CONSTS) | ({"x", "y", "z"} if allow_space else set())
    uses_space = False
    called = {id(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and (isinstance(node.value, bool)
                                               or not isinstance(node.value, (int, float))):
            raise ValueError(f"formula '{value}' holds the constant {node.value!r}; only numbers are allowed")  # noqa: TRY004
        if isinstance(node, ast.Name) and node.id in _FUNCS and id(node) not in called:
            raise ValueError(f"formula '{value}' names the function '{node.id}' without calling it")
        if not isinstance(node, _NODES):
            raise ValueError(f"formula '{value}' uses {type(node).__name__}, which is not allowed")  # noqa: TRY004
        if isinstance(node, ast.Call) and not (isinstance(node.func, ast.Name) and node.func.id in _FUNCS):
            raise ValueError(f"formula '{value}' calls an unknown function; known: {sorted(_FUNCS)}")
        if isinstance(node, ast.Call) and len(node.args) != _ARITY[node.func.id]:
            n = _ARITY[node.func.id]
            raise ValueError(f"formula '{value}': {node.func.id}() takes {n} argument{'s' if n > 1 else ''}, "
                             f"got {len(node.args)}")
        if isinstance(node, ast.Name) and node.id not in allowed and node.id not in _FUNCS:
            where = "t, x, y, z" if allow_space else "t"
            raise ValueError(f"formula '{value}' uses unknown name '{node.id}' (allowed: {where}, pi, e)")
        if isinstance(node, ast.Name) and node.id in {"x", "y", "z"}:
            uses_space = True
    tree, literals = _literals_as_floats(tree)
    code = compile(tree, f"<scene {key}>", "eval")
    grid = compile(ast.fix_missing_locations(_OnArrays().visit(copy.deepcopy(tree))), f"<scene {key}>", "eval")
    return ScalarFunction(text=value, uses_space=uses_space, _code=code, _literals=literals, _grid_code=grid)


def _literals_as_floats(tree: ast.Expression) -> tuple[ast.Expression, dict[str, np.float64]]:
    """Replace each number literal by a name bound to its float64 value.

    A name is not folded by the compiler and is a numpy float in the evaluation, so the
    arithmetic is float64 throughout (see the module docstring): ``9**9**9`` is ``inf``.
    """
    literals: dict[str, np.float64] = {}

    class _Swap(ast.NodeTransformer):
        def visit_Constant(self, node):
            name = f"_c{len(literals)}"
            try:
                literals[name] = np.float64(node.value)
            except OverflowError:  # an integer literal beyond the float range
                literals[name] = np.float64(np.inf)
            return ast.copy_location(ast.Name(id=name, ctx=ast.Load()), node)

    tree = ast.fix_missing_locations(_Swap().visit(tree))
    return tree, literals
