"""Typed exceptions of wbcvfi.

Every error a user can cause names the culprit and, where there is a finite set of valid
choices, lists them.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


class WbcvfiError(Exception):
    """Base class of all wbcvfi errors."""


class UnknownNameError(WbcvfiError, KeyError):
    """An unknown robot, frame, joint, key, ... was requested.

    Attributes: ``kind`` (e.g. ``"frame"``), ``name`` (what was asked), ``choices`` (valid names).
    """

    def __init__(self, kind: str, name: Any, choices: Iterable[str], *, where: str = "") -> None:
        self.kind = kind
        self.name = name
        self.choices = sorted(str(c) for c in choices)
        shown = ", ".join(self.choices[:60])
        if len(self.choices) > 60:
            shown += f", ... ({len(self.choices)} in all)"
        loc = f" in {where}" if where else ""
        self.message = f"unknown {kind} {name!r}{loc}; valid choices: {shown}"
        super().__init__(self.message)

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return self.message


class ShapeError(WbcvfiError, ValueError):
    """An array argument has the wrong shape or type."""


class NotUnitError(WbcvfiError, ValueError):
    """A dual quaternion that must be unit is not (norm deviates beyond tolerance)."""


class ConfigError(WbcvfiError, ValueError):
    """Invalid experiment configuration (YAML): names the file and the key path."""


class QPError(WbcvfiError, RuntimeError):
    """A QP could not be solved. ``problem`` carries the failing problem for inspection."""

    def __init__(self, message: str, problem: Any = None, status: str | None = None) -> None:
        super().__init__(message)
        self.problem = problem
        self.status = status


class InfeasibleQPError(QPError):
    """The QP is (primal) infeasible; ``problem`` carries it."""


class NonFiniteError(WbcvfiError, FloatingPointError):
    """A NaN or inf was about to leave a controller or model."""


def check_shape(name: str, value: Any, shape: tuple[int | None, ...]) -> None:
    """Raise :class:`ShapeError` naming ``name`` unless ``value.shape`` ends with ``shape``.

    ``None`` in ``shape`` matches any size.
    """
    s = getattr(value, "shape", None)
    if s is None:
        raise ShapeError(f"{name} must be a numpy array of shape (..., {shape}), got {type(value).__name__}")
    if len(s) < len(shape) or any(
        want is not None and got != want for got, want in zip(s[len(s) - len(shape):], shape)
    ):
        raise ShapeError(f"{name} must have shape (..., {', '.join('n' if w is None else str(w) for w in shape)}), got {s}")
