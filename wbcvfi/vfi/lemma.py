"""Lemma 4.1: conditions under which the second-order VFI (4.3) keeps d̃(t) ≥ 0 (thesis (4.9)-(4.19)).

Lemma 4.1 (as stated in the thesis): with η_d, η_p ∈ (0, ∞), η_d² − 4 η_p > 0, d̃(0) = d̃_0 > 0,
d̃̇(0) = d̃̇_0 ∈ ℝ and η_d > 2 |d̃̇_0| / d̃_0, every smooth d̃ satisfying d̃̈ ≥ −η_d d̃̇ − η_p d̃ stays ≥ 0.

Proof sketch (checked here numerically): the comparison system z̈ = −η_d ż − η_p z (4.9) has the
solution (4.16)-(4.17)

    z(t) = c1 exp(r1 t) + c2 exp(r2 t),   r1,2 = (−η_d ± sqrt(η_d² − 4 η_p)) / 2,   r2 < r1 < 0,
    c1 = (d̃̇_0 − d̃_0 r2) / (r1 − r2),     c2 = (d̃_0 r1 − d̃̇_0) / (r1 − r2),

and d̃(t) ≥ z(t) (4.18)-(4.19). The thesis' conditions give c1 > |c2|, hence z ≥ 0. They are sufficient,
not necessary: since c1 + c2 = d̃_0 > 0, z stays ≥ 0 exactly when c1 ≥ 0, i.e. d̃̇_0 ≥ r2 d̃_0 (an
approach rate up to |r2| ≥ η_d/2 instead of η_d/2). :class:`LemmaCheck` reports both: ``ok`` (the thesis'
conditions, which trigger the warning) and ``exact_ok`` (c1 ≥ 0 with real distinct roots).

For keep-inside rows (4.8) the same holds for −d̃ (the margin d_safe − d).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbcvfi.errors import ShapeError
from wbcvfi.vfi.rows import SIDES, SafeDistance
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["LemmaWarning", "LemmaCheck", "check_lemma_4_1", "check_terms", "comparison_solution"]


class LemmaWarning(UserWarning):
    """Gains or initial state break the conditions of Lemma 4.1 for some row."""


@dataclass
class LemmaCheck:
    """Per-row result of :func:`check_lemma_4_1` (all arrays (k,)).

    ``d0``/``d0_dot``: d̃(0) [units of d] and d̃̇(0) [per s] (sign-flipped for inside rows);
    ``gains_ok``: η_d > 0, η_p > 0, η_d² − 4η_p > 0; ``initial_ok``: d̃_0 > 0 and η_d > 2|d̃̇_0|/d̃_0;
    ``ok``: both; ``eta_d_min``: 2|d̃̇_0|/d̃_0; ``r1, r2, c1, c2``: (4.16)-(4.17) (NaN without real
    distinct roots); ``exact_ok``: the tight condition c1 ≥ 0 (see module docstring); ``messages``:
    one text per failing row.
    """

    names: list[str]
    eta_d: np.ndarray
    eta_p: np.ndarray
    d0: np.ndarray
    d0_dot: np.ndarray
    gains_ok: np.ndarray
    initial_ok: np.ndarray
    eta_d_min: np.ndarray
    r1: np.ndarray
    r2: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    exact_ok: np.ndarray
    messages: list[str] = field(default_factory=list)

    @property
    def ok(self) -> np.ndarray:
        return self.gains_ok & self.initial_ok

    def __bool__(self) -> bool:
        return bool(np.all(self.ok))


def _vec(name: str, a: Any, k: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim > 1 or (a.ndim == 1 and a.shape != (k,)):
        raise ShapeError(f"{name} must be a scalar or have shape ({k},), got {a.shape}")
    return np.broadcast_to(a, (k,)).astype(float)


def check_lemma_4_1(d_tilde0: Any, d_tilde_dot0: Any, *, eta_d: Any, eta_p: Any,
                    names: Sequence[str] | None = None, warn: bool = True) -> LemmaCheck:
    """Check Lemma 4.1 per row for d̃(0) (k,), d̃̇(0) (k,) and gains η_d [1/s], η_p [1/s²] (scalar or (k,)).

    Emits one :class:`LemmaWarning` per failing row (naming it) if ``warn``.
    """
    d0 = np.atleast_1d(np.asarray(d_tilde0, dtype=float))
    if d0.ndim != 1:
        raise ShapeError(f"d_tilde0 must be a scalar or 1-D, got shape {d0.shape}")
    k = d0.shape[0]
    dd0 = _vec("d_tilde_dot0", d_tilde_dot0, k)
    ed, ep = _vec("eta_d", eta_d, k), _vec("eta_p", eta_p, k)
    names = list(names) if names is not None else [f"row{i}" for i in range(k)]
    if len(names) != k:
        raise ShapeError(f"{len(names)} names for {k} rows")
    disc = ed * ed - 4.0 * ep
    gains_ok = (ed > 0) & (ep > 0) & (disc > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        eta_min = np.where(d0 > 0, 2.0 * np.abs(dd0) / d0, np.inf)
        sq = np.sqrt(np.where(disc > 0, disc, np.nan))
    initial_ok = (d0 > 0) & (ed > eta_min)
    r1, r2 = (-ed + sq) / 2.0, (-ed - sq) / 2.0
    c1, c2 = (dd0 - d0 * r2) / (r1 - r2), (d0 * r1 - dd0) / (r1 - r2)
    exact_ok = gains_ok & (d0 >= 0) & (c1 >= 0)
    messages = []
    for i in np.flatnonzero(~(gains_ok & initial_ok)):
        why = []
        if not (ed[i] > 0 and ep[i] > 0):
            why.append(f"gains must be positive (eta_d={ed[i]:g}, eta_p={ep[i]:g})")
        if not disc[i] > 0:
            why.append(f"eta_d^2 - 4 eta_p = {disc[i]:g} <= 0")
        if not d0[i] > 0:
            why.append(f"d_tilde(0) = {d0[i]:g} <= 0 (already at or past the safe distance)")
        elif not ed[i] > eta_min[i]:
            why.append(f"eta_d = {ed[i]:g} <= 2|d_tilde_dot(0)|/d_tilde(0) = {eta_min[i]:g}")
        msg = f"Lemma 4.1 conditions broken for row {names[i]!r}: " + "; ".join(why)
        messages.append(msg)
        if warn:
            warnings.warn(msg, LemmaWarning, stacklevel=2)
    return LemmaCheck(names, ed, ep, d0, dd0, gains_ok, initial_ok, eta_min, r1, r2, c1, c2, exact_ok, messages)


def check_terms(terms: DistanceTerms, q_dot: Any, *, eta_d: Any, eta_p: Any, d_safe: Any = 0.0,
                side: str | Sequence[str] = "outside", use_residual: bool = True, warn: bool = True) -> LemmaCheck:
    """:func:`check_lemma_4_1` at the current state: d̃ = d − d_safe, d̃̇ = J q̇ + ζ − ḋ_safe (ζ and ḋ_safe
    dropped if not ``use_residual``), sign-flipped for "inside" rows."""
    sd = d_safe if isinstance(d_safe, SafeDistance) else SafeDistance(d_safe)
    sides = [side] * terms.k if isinstance(side, str) else list(side)
    if len(sides) != terms.k or any(s not in SIDES for s in sides):
        raise ShapeError(f"side must be 'outside'/'inside' (one or {terms.k}), got {side!r}")
    sign = np.array([SIDES[s] for s in sides])
    dt = terms.d - np.asarray(sd.value, float)
    dtd = terms.J @ np.asarray(q_dot, float) + ((terms.zeta - np.asarray(sd.dot, float)) if use_residual else 0.0)
    return check_lemma_4_1(sign * dt, sign * dtd, eta_d=eta_d, eta_p=eta_p, names=terms.names, warn=warn)


def comparison_solution(t: Any, d_tilde0: float, d_tilde_dot0: float, *, eta_d: float,
                        eta_p: float) -> tuple[np.ndarray, np.ndarray]:
    """z(t), ż(t) of z̈ = −η_d ż − η_p z, z(0) = d̃_0, ż(0) = d̃̇_0, by (4.16)-(4.17) (needs η_d² > 4η_p)."""
    disc = eta_d * eta_d - 4.0 * eta_p
    if not disc > 0:
        raise ShapeError(f"(4.16) needs real distinct roots: eta_d^2 - 4 eta_p = {disc:g} <= 0")
    sq = np.sqrt(disc)
    r1, r2 = (-eta_d + sq) / 2.0, (-eta_d - sq) / 2.0
    c1, c2 = (d_tilde_dot0 - d_tilde0 * r2) / (r1 - r2), (d_tilde0 * r1 - d_tilde_dot0) / (r1 - r2)
    t = np.asarray(t, dtype=float)
    e1, e2 = np.exp(r1 * t), np.exp(r2 * t)
    return c1 * e1 + c2 * e2, c1 * r1 * e1 + c2 * r2 * e2
