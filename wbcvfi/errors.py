"""Typed exceptions of wbcvfi.

Every error a user can cause names the culprit and, where there is a finite set of valid
choices, lists them.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import Any


class WbcvfiError(Exception):
    """Base class of all wbcvfi errors."""


class UnknownNameError(WbcvfiError, KeyError):
    """An unknown robot, frame, joint, key, ... was requested.

    Attributes: ``kind`` (e.g. ``"frame"``), ``name`` (what was asked), ``choices`` (valid names).
    """

    #: At most this many valid choices are listed (the close matches first).
    SHOWN = 20

    def __init__(self, kind: str, name: Any, choices: Iterable[str], *, where: str = "") -> None:
        self.kind = kind
        self.name = name
        self.choices = sorted(str(c) for c in choices)
        self.close = close_matches(str(name), self.choices)
        loc = f" in {where}" if where else ""
        guess = f"did you mean {' or '.join(repr(c) for c in self.close[:3])}? " if self.close else ""
        if len(self.choices) <= self.SHOWN:
            shown = "valid choices: " + ", ".join(self.close + [c for c in self.choices if c not in self.close])
        elif self.close:
            shown = f"valid choices ({len(self.choices)} in all), the closest: " + ", ".join(self.close) + ", ..."
        else:
            shown = "valid choices: " + ", ".join(self.choices[: self.SHOWN]) + f", ... ({len(self.choices)} in all)"
        self.message = f"unknown {kind} {name!r}{loc}; {guess}{shown}"
        super().__init__(self.message)

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return self.message


def close_matches(name: str, choices: Iterable[str], n: int = 5) -> list[str]:
    """The choices closest to ``name`` (difflib's ratio >= 0.6, case-insensitive; a case-insensitive
    equal name first, then names that contain it), best first, at most ``n``."""
    choices = list(choices)
    low = {c.lower(): c for c in choices}
    key = name.lower()
    out = [low[key]] if key in low else []
    out += [low[c] for c in difflib.get_close_matches(key, list(low), n=n, cutoff=0.6)]
    if len(key) >= 3:
        out += sorted((c for c in choices if key in c.lower()), key=len)
    return list(dict.fromkeys(out))[:n]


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
