"""Derived values of a sweep: small arithmetic expressions over other values, evaluated safely.

An expression is Python arithmetic (``+ - * / ** %``, unary minus, comparisons are not allowed) over
numbers, vectors (``[a, b, c]``, element-wise with NumPy broadcasting), indexing (``v[2]``), the
functions :data:`FUNCTIONS` and the constants ``pi`` and ``e``. Names are looked up by the caller:
a dotted key of the experiment (``constraints.ee_ball.eta_p``) or the name of a sweep variable.
Nothing else is evaluated (no attribute access on objects, no calls of other functions).
"""

from __future__ import annotations

import ast
import math
import operator
from typing import Any, Callable

import numpy as np

from wbcvfi.errors import ConfigError

__all__ = ["FUNCTIONS", "Expression"]

#: Functions an expression may call (NumPy, so they act element-wise on vectors).
FUNCTIONS: dict[str, Callable[..., Any]] = {
    "sqrt": np.sqrt, "abs": np.abs, "exp": np.exp, "log": np.log, "log10": np.log10,
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "min": np.minimum, "max": np.maximum,
    "norm": np.linalg.norm, "unit": lambda v: np.asarray(v, float) / np.linalg.norm(v),
    "clip": np.clip, "round": np.round, "dot": np.dot, "cross": np.cross,
}
CONSTANTS = {"pi": math.pi, "e": math.e}
_BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
           ast.Pow: operator.pow, ast.Mod: operator.mod}
_UNARY = {ast.USub: operator.neg, ast.UAdd: operator.pos}


def _dotted(node: ast.AST) -> str | None:
    """``a.b.c`` (Name/Attribute chain) -> "a.b.c"; None for anything else."""
    parts: list[str] = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
        return ".".join(reversed(parts))
    return None


class Expression:
    """A parsed expression; :attr:`names` are the dotted keys / variables it reads."""

    def __init__(self, text: str, *, where: str) -> None:
        self.text, self.where = text, where
        try:
            self.tree = ast.parse(text, mode="eval").body
        except SyntaxError as exc:
            raise ConfigError(f"{where}: expr {text!r} is not a valid expression: {exc.msg}") from None
        self.names: list[str] = []
        self._scan(self.tree)

    def _fail(self, what: str) -> ConfigError:
        return ConfigError(f"{self.where}: expr {self.text!r}: {what}; allowed: numbers, [vectors], + - * / ** %, "
                           f"indexing, names (dotted keys or vars), {', '.join(sorted(FUNCTIONS))}, pi, e")

    def _scan(self, node: ast.AST) -> None:
        name = _dotted(node)
        if name is not None:
            if name not in CONSTANTS and name not in self.names:
                self.names.append(name)
            return
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise self._fail(f"constant {node.value!r} is not a number")
        elif isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            self._scan(node.left), self._scan(node.right)
        elif isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            self._scan(node.operand)
        elif isinstance(node, (ast.List, ast.Tuple)):
            for x in node.elts:
                self._scan(x)
        elif isinstance(node, ast.Subscript):
            self._scan(node.value), self._scan(node.slice)
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            if node.func.id not in FUNCTIONS:
                raise self._fail(f"unknown function {node.func.id!r}")
            for x in node.args:
                self._scan(x)
        else:
            raise self._fail(f"{type(node).__name__} is not allowed")

    def evaluate(self, lookup: Callable[[str], Any]) -> Any:
        """The value (float or list of floats); ``lookup(name)`` gives each name's value."""
        try:
            out = self._eval(self.tree, lookup)
        except ConfigError:
            raise
        except Exception as exc:  # noqa: BLE001 - any arithmetic failure is the expression's fault
            raise ConfigError(f"{self.where}: expr {self.text!r} failed: {type(exc).__name__}: {exc}") from None
        arr = np.asarray(out, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"{self.where}: expr {self.text!r} gave a non-finite value {arr.tolist()!r}")
        return float(arr) if arr.ndim == 0 else arr.tolist()

    def _eval(self, node: ast.AST, lookup: Callable[[str], Any]) -> Any:
        name = _dotted(node)
        if name is not None:
            if name in CONSTANTS:
                return CONSTANTS[name]
            v = lookup(name)
            return np.asarray(v, dtype=float) if isinstance(v, list) else v
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.BinOp):
            return _BINARY[type(node.op)](self._eval(node.left, lookup), self._eval(node.right, lookup))
        if isinstance(node, ast.UnaryOp):
            return _UNARY[type(node.op)](self._eval(node.operand, lookup))
        if isinstance(node, (ast.List, ast.Tuple)):
            return np.array([self._eval(x, lookup) for x in node.elts], dtype=float)
        if isinstance(node, ast.Subscript):
            return np.asarray(self._eval(node.value, lookup))[int(self._eval(node.slice, lookup))]
        assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        return FUNCTIONS[node.func.id](*[self._eval(x, lookup) for x in node.args])
