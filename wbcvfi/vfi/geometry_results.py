"""What a query of :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs` leaves behind, built lazily from the arrays of
the last call: the witnesses (:class:`Witnesses`), feature kinds and signatures, contact rows in use, and the failed
coal queries (:class:`CoalQueryWarning`: bounding-sphere bounds and centre lines instead; found by the compiled
checks :func:`finish_query` / :func:`failed_queries`)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT
from wbcvfi.vfi.geometry_compiled import KIND_NAMES
from wbcvfi.vfi.geometry_pairs_numpy import fill_skipped
from wbcvfi.vfi.geometry_rows import VertexRow

__all__ = ["CoalQueryWarning", "PairResults", "Witnesses", "failed_queries", "finish_query", "row_name"]

_JIT = {"cache": True, "nogil": True}
_JIT_NO_RC = JIT_NO_REFCOUNT  # (no reference counting: kernels that allocate nothing; wbcvfi.address_table)


class CoalQueryWarning(UserWarning):
    """coal returned no usable distance for a pair (a failed GJK/EPA in deep penetration: non-finite or absurd
    values); its row uses the bounding-sphere lower bound and the centre line instead (named once per pair)."""


#: a |distance| (m) beyond this from coal is a failed query, not a distance
_ABSURD_DISTANCE = 1e6


def row_name(geom1: str, geom2: str) -> str:
    """Row name of a coal pair: ``coal:<geom1>|<geom2>``."""
    return f"coal:{geom1}|{geom2}"


@dataclass(frozen=True)
class Witnesses:
    """Witness points p1, p2 (k, 3) [m] and unit normals n (k, 3) (from 1 to 2) of the last query."""

    p1: np.ndarray
    p2: np.ndarray
    n: np.ndarray
    d: np.ndarray


@numba.njit(**_JIT_NO_RC)
def _finish_query(d, p1, n, queried, read, lb, absurd, bad, measured):  # noqa: ANN001, ANN201
    """After coal's queries of the ``queried`` pairs (witnesses ``read`` for some): failed queries into ``bad``
    (non-finite or absurd d of a queried pair, non-finite witnesses of a read one), the other pairs' d = lb, NaN
    witnesses where not read, ``measured`` = queried and not bad. Returns (any bad, all measured)."""
    any_bad = False
    all_measured = True
    for i in range(d.shape[0]):
        b = False
        if queried[i]:
            b = not (abs(d[i]) <= absurd)  # (NaN fails the comparison)
        else:
            d[i] = lb[i]
        if read[i]:
            if not b:
                for c in range(3):
                    if not (np.isfinite(p1[i, c]) and np.isfinite(n[i, c])):
                        b = True
        else:
            for c in range(3):
                p1[i, c] = np.nan
                n[i, c] = np.nan
        bad[i] = b
        any_bad |= b
        measured[i] = queried[i] and not b
        all_measured &= measured[i]
    return any_bad, all_measured


@numba.njit(**_JIT_NO_RC)
def _failed_distances(d, read, absurd, out):  # noqa: ANN001, ANN202
    bad = False
    for i in range(d.shape[0]):
        out[i] = read[i] and not (abs(d[i]) <= absurd)  # (NaN fails the comparison)
        bad |= out[i]
    return bad


@numba.njit(**_JIT_NO_RC)
def _failed_witnesses(d, p1, n, read, witness, absurd, out):  # noqa: ANN001, ANN202
    bad = False
    for i in range(d.shape[0]):
        b = read[i] and not (abs(d[i]) <= absurd)
        if witness[i] and not b:
            for c in range(3):
                if not (np.isfinite(p1[i, c]) and np.isfinite(n[i, c])):
                    b = True
        out[i] = b
        bad |= b
    return bad


def failed_queries(d: np.ndarray, p1: np.ndarray | None, n: np.ndarray | None, read: np.ndarray,
                   witness: np.ndarray | None, absurd: float, out: np.ndarray) -> bool:
    """Failed coal queries into ``out`` (k,) bool: the pairs ``read`` whose distance is not a number with
    |d| ≤ ``absurd`` [m], or (where ``witness`` and p1 are given) whose witness point p1 or normal n is not
    finite; returns whether any failed. (Entries of d, p1, n outside ``read`` / ``witness`` are not looked at.)"""
    if p1 is None or witness is None:
        return bool(_failed_distances(d, read, float(absurd), out))
    return bool(_failed_witnesses(d, p1, n, read, witness, float(absurd), out))


def finish_query(d: np.ndarray, p1: np.ndarray, n: np.ndarray, queried: np.ndarray, read: np.ndarray,
                 lb: np.ndarray, absurd: float) -> tuple[np.ndarray, np.ndarray, bool, bool]:
    """:func:`_finish_query`: returns (bad (k,), measured (k,), any bad, all measured); d, p1, n completed in place
    (pairs not queried: d = lb [m]; witnesses not read: NaN)."""
    k = d.shape[0]
    bad, measured = np.empty(k, np.bool_), np.empty(k, np.bool_)
    any_bad, all_measured = _finish_query(d, p1, n, queried, read, lb, float(absurd), bad, measured)
    return bad, measured, bool(any_bad), bool(all_measured)


class PairResults:
    """The ``last_*`` results and failure handling of :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs` (a mixin:
    it reads the pairs' ``_last_raw``, ``_stage``, ``_feature_stage``, ``_features_of``, ``_broad``, ``_model``)."""

    _active_raw: np.ndarray | None = None  # the per-step path's rows-with-derivatives array, copied on first read

    @property
    def last_active(self) -> np.ndarray:
        """(rows,) bool: the rows of the last call that carry an exact row (J = 0 elsewhere). After the engine's
        per-step path (:meth:`_set_last_active`) a copy of its array, taken on the first read after that call."""
        if self._active_raw is not None:
            self._last_active, self._active_raw = self._active_raw.copy(), None
        return self._last_active

    @last_active.setter
    def last_active(self, value: np.ndarray) -> None:
        self._last_active, self._active_raw = value, None

    def _set_last_active(self, ok: np.ndarray) -> None:
        """``last_active`` = a copy of ``ok`` (rows,) bool, taken when read (the caller rewrites ``ok`` only at its
        next call, which sets it again)."""
        self._active_raw = ok

    @property
    def last(self) -> Witnesses | None:
        """:class:`Witnesses` of the last query (built on first access: p2 = p1 + d n)."""
        if self._last_raw is not None:
            p1, d, n = self._last_raw  # (copies: the engine's per-step path rewrites its arrays at every call)
            p1, d, n = p1.copy(), d.copy(), n.copy()
            self._last, self._last_raw = Witnesses(p1, p1 + d[:, None] * n, n, d), None
        return self._last

    @last.setter
    def last(self, value: Witnesses | None) -> None:
        self._last, self._last_raw = value, None

    def _set_last(self, p1: np.ndarray, d: np.ndarray, n: np.ndarray) -> None:
        self._last_raw = (p1, d, n)

    @property
    def last_features(self) -> list[tuple[str, str]]:
        """(kind 1, kind 2) per pair of the last second-order ``"curvature"`` call."""
        if self._feature_stage is not None:
            self._last_features = [(KIND_NAMES[a], KIND_NAMES[b]) for a, b in self._feature_stage[0].tolist()]
        return self._last_features

    @last_features.setter
    def last_features(self, value: list[tuple[str, str]]) -> None:
        self._last_features, self._feature_stage = value, None

    @property
    def last_contacts(self) -> list[tuple[int, VertexRow]]:
        """(row, :class:`~wbcvfi.vfi.geometry_rows.VertexRow`) of the contact rows in use at the last call."""
        if self._stage is None:
            return self._last_contacts
        st = self._stage
        side = st["plane_side"]
        return [(int(r), VertexRow(st["P"][r, 0].copy(), int(1 - side[r]), float(st["gaps"][r])))
                for r in np.flatnonzero(side >= 0)]

    @last_contacts.setter
    def last_contacts(self, value: list[tuple[int, VertexRow]]) -> None:
        self._last_contacts, self._stage = value, None

    def feature_signatures(self) -> list[tuple[tuple, tuple]]:
        """Feature identities (support-set vertex indices, or kind) of both sides of every pair at the
        last second-order ``"curvature"`` call: equal signatures at two states mean no feature switch.
        (After a compiled call the support sets are recomputed here by the numpy classifier, which
        ``tests/test_coal_compiled.py`` checks gives the compiled call's kinds.)"""
        if self._feature_stage is not None:
            R, pos, act = self._feature_stage[1:]
            w = self.last
            self._features_of.features(R, pos, w.p1, w.p2, w.n, None if act.all() else act)
        return self._features_of.signatures()

    def _failures(self, d: np.ndarray, p1: np.ndarray | None, n: np.ndarray | None, read: np.ndarray,
                  witness: np.ndarray | None, lb: np.ndarray | None = None) -> np.ndarray:
        """Pairs (of those ``read``) whose coal query failed (non-finite or absurd d, or witnesses where read):
        their d becomes the bounding-sphere lower bound (−1 m if unbounded), their witnesses (if given) the
        sphere centre line, so that their rows still push the bodies apart; named once in a
        :class:`CoalQueryWarning` and in :attr:`last_failed`. Returns the mask."""
        bad = np.empty(len(d), np.bool_)
        if not failed_queries(d, p1, n, read, witness, _ABSURD_DISTANCE, bad):  # (NaN fails the comparison)
            self.last_failed = []
            return bad
        self._handle_failures(bad, lb, *self._model.placements(), d, p1, n)
        return bad

    def _handle_failures(self, bad: np.ndarray, lb: np.ndarray | None, R: np.ndarray, pos: np.ndarray,
                         d: np.ndarray, p1: np.ndarray | None, n: np.ndarray | None) -> None:
        """The failed pairs ``bad`` (see :meth:`_failures`): bounds and centre lines, names, the warning."""
        self.last_failed = [row_name(*self.pairs[i]) for i in np.flatnonzero(bad)]
        if lb is None:
            lb = self._broad.lower_bounds(R, pos)
        bound = np.where(np.isfinite(lb), lb, -1.0)
        if p1 is None:
            d[bad] = bound[bad]
        else:
            fill_skipped(self, bad, bound, R, pos, d, p1, n)
        new = [nm for nm in self.last_failed if nm not in self._warned]
        if new:
            self._warned.update(new)
            warnings.warn(f"coal returned no usable distance for {new} (deep penetration?): the bounding-sphere "
                          "lower bound and the centre line are used for these rows", CoalQueryWarning, stacklevel=4)
