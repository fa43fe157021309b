"""Scalar functions of time (and reference position) given in a scene.

A value in a scene may be a number, a formula string such as ``"0.5*t"`` or
``"1e-3*sin(2*pi*t)*x"``, or a table ``{t = [...], value = [...]}`` interpolated
piecewise linearly (held constant outside). Formulas are parsed once with :mod:`ast`
against a whitelist, so a typo fails when the scene is loaded, not mid-run.
"""

from __future__ import annotations

import ast
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["ScalarFunction", "parse_scalar_function"]

_FUNCS: dict[str, Callable] = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
    "sqrt": np.sqrt, "abs": np.abs, "tanh": np.tanh, "arctan": np.arctan,
    "minimum": np.minimum, "maximum": np.maximum, "where": np.where, "heaviside": np.heaviside,
    "min": np.minimum, "max": np.maximum,
}
_CONSTS = {"pi": np.pi, "e": np.e}
_NODES = (
    ast.Expression, ast.BinOp, ast.UnaryOp, ast.Call, ast.Name, ast.Load, ast.Constant,
    ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub, ast.UAdd, ast.Mod,
    ast.Compare, ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.IfExp,
)


@dataclass(frozen=True)
class ScalarFunction:
    """f(t, x, y, z): a number, a formula or a table; ``x, y, z`` are reference coordinates [mm]."""

    text: str
    constant: float | None = None
    table: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    uses_space: bool = False
    _code: object = field(default=None, compare=False, repr=False)

    def __call__(self, t: float, x=None) -> np.ndarray | float:
        """Evaluate at time ``t`` [s]; ``x`` is ``(3, n)`` when the formula uses space."""
        if self.constant is not None:
            value = self.constant
        elif self.table is not None:
            value = float(np.interp(t, self.table[0], self.table[1]))
        else:
            names = dict(_CONSTS, t=t)
            if x is not None:
                names.update(x=x[0], y=x[1], z=x[2])
            elif self.uses_space:
                raise ValueError(f"'{self.text}' depends on x, y, z: give the points")
            value = eval(self._code, {"__builtins__": {}, **_FUNCS}, names)
        if x is not None:
            return np.broadcast_to(np.asarray(value, dtype=float), (x.shape[1],)).copy()
        return float(value)


def parse_scalar_function(value, *, allow_space: bool, key: str) -> ScalarFunction:
    """Turn a scene value into a :class:`ScalarFunction`; raises ``ValueError`` naming what is wrong."""
    if isinstance(value, bool):
        raise ValueError(f"expected a number, a formula string or a table, got the boolean {value}")
    if isinstance(value, (int, float)):
        return ScalarFunction(text=repr(value), constant=float(value))
    if isinstance(value, dict):
        if set(value) != {"t", "value"}:
            raise ValueError(f"a table needs exactly the keys 't' and 'value', got {sorted(value)}")
        t, v = value["t"], value["value"]
        if not (isinstance(t, list) and isinstance(v, list) and len(t) == len(v) >= 1):
            raise ValueError("a table needs lists 't' and 'value' of equal, non-zero length")
        if any(not isinstance(a, (int, float)) or isinstance(a, bool) for a in t + v):
            raise ValueError("table entries must be numbers")
        if any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError(f"table times must increase strictly, got {t}")
        return ScalarFunction(text=str(value), table=(tuple(map(float, t)), tuple(map(float, v))))
    if not isinstance(value, str):
        raise ValueError(f"expected a number, a formula string or a table, got {type(value).__name__}")
    try:
        tree = ast.parse(value, mode="eval")
    except SyntaxError as err:
        raise ValueError(f"formula '{value}' does not parse: {err.msg}") from None
    allowed = {"t"} | set(_CONSTS) | ({"x", "y", "z"} if allow_space else set())
    uses_space = False
    called = {id(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and (isinstance(node.value, bool)
                                               or not isinstance(node.value, (int, float))):
            raise ValueError(f"formula '{value}' holds the constant {node.value!r}; only numbers are allowed")
        if isinstance(node, ast.Name) and node.id in _FUNCS and id(node) not in called:
            raise ValueError(f"formula '{value}' names the function '{node.id}' without calling it")
        if not isinstance(node, _NODES):
            raise ValueError(f"formula '{value}' uses {type(node).__name__}, which is not allowed")
        if isinstance(node, ast.Call) and not (isinstance(node.func, ast.Name) and node.func.id in _FUNCS):
            raise ValueError(f"formula '{value}' calls an unknown function; known: {sorted(_FUNCS)}")
        if isinstance(node, ast.Name) and node.id not in allowed and node.id not in _FUNCS:
            where = "t, x, y, z" if allow_space else "t"
            raise ValueError(f"formula '{value}' uses unknown name '{node.id}' (allowed: {where}, pi, e)")
        if isinstance(node, ast.Name) and node.id in {"x", "y", "z"}:
            uses_space = True
    code = compile(tree, f"<scene {key}>", "eval")
    return ScalarFunction(text=value, uses_space=uses_space, _code=code)
