"""Resolution of user pair requests into geometry pairs of a robot's collision model.

A *name spec* is a geometry name (``"arm_left_4_link_0"``), a link (frame) name
(``"arm_left_4_link"``: every geometry attached to it), a glob pattern over both
(``"arm_left_*"``), or a sequence of these. A pair request ``(A, B)`` expands to the
Cartesian product of the two sides' geometries.

Robot–robot pairs must be active in ``robot.collision_model`` (pairs on the same joint and
SRDF-disabled pairs are not): an explicitly requested single geometry pair that is inactive
raises :class:`InactivePairError`; inactive pairs that come from expanding links or patterns
are listed in the ``excluded`` mapping with the reason, never dropped silently.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from wbcvfi.errors import UnknownNameError, WbcvfiError

__all__ = ["GeometryIndex", "InactivePairError", "NameSpec", "PairRequest", "Resolution"]

NameSpec = str | Sequence[str]
PairRequest = tuple[NameSpec, NameSpec]
_GLOB = set("*?[")


class InactivePairError(WbcvfiError, ValueError):
    """An explicitly requested robot–robot geometry pair is not an active collision pair."""


@dataclass
class Resolution:
    """Resolved pairs (in request order, deduplicated) and excluded pairs with reasons."""

    pairs: list[tuple[str, str]] = field(default_factory=list)
    excluded: dict[tuple[str, str], str] = field(default_factory=dict)
    _seen: set[frozenset[str]] = field(default_factory=set, repr=False)

    def add(self, a: str, b: str) -> None:
        key = frozenset((a, b))
        if key not in self._seen:
            self._seen.add(key)
            self.pairs.append((a, b))

    def exclude(self, a: str, b: str, reason: str) -> None:
        if frozenset((a, b)) not in self._seen:
            self.excluded.setdefault((a, b), reason)


class GeometryIndex:
    """Names of a set of geometries with their links (frame names), for spec expansion."""

    def __init__(self, geometries: Sequence[str], links: Sequence[str], kind: str, where: str = "") -> None:
        self.geometries = list(geometries)
        self.links = list(links)
        self.kind, self.where = kind, where
        self._set = set(self.geometries)

    def expand(self, spec: NameSpec) -> tuple[list[str], bool]:
        """Geometries named by ``spec`` and whether it named exactly one geometry by its name."""
        if isinstance(spec, str):
            return self._expand_one(spec), spec in self._set
        out: list[str] = []
        for s in spec:
            out += [g for g in self._expand_one(s) if g not in out]
        return out, False

    def _expand_one(self, spec: Any) -> list[str]:
        if not isinstance(spec, str):
            raise UnknownNameError(self.kind, spec, self._choices(), where=self.where)
        if spec in self._set:
            return [spec]
        if _GLOB & set(spec):
            hits = [g for g, link in zip(self.geometries, self.links)
                    if fnmatch.fnmatchcase(g, spec) or fnmatch.fnmatchcase(link, spec)]
        else:
            hits = [g for g, link in zip(self.geometries, self.links) if link == spec]
        if not hits:
            raise UnknownNameError(self.kind, spec, self._choices(), where=self.where)
        return hits

    def _choices(self) -> list[str]:
        return sorted(set(self.geometries)) + sorted(set(self.links) - self._set)


def resolve_self_pairs(
    index: GeometryIndex,
    requests: Iterable[PairRequest],
    active: Sequence[tuple[str, str]],
    joint_of: dict[str, int],
) -> Resolution:
    """Expand robot–robot pair requests; see the module docstring for the rules."""
    active_set = {frozenset(p) for p in active}
    res = Resolution()
    for req in requests:
        if isinstance(req, str) or len(req) != 2:
            raise WbcvfiError(f"a pair request must be (names, names), got {req!r}")
        side_a, exact_a = index.expand(req[0])
        side_b, exact_b = index.expand(req[1])
        for a in side_a:
            for b in side_b:
                if frozenset((a, b)) in active_set:
                    res.add(a, b)
                    continue
                why = ("same geometry" if a == b else "same joint (rigidly attached)"
                       if joint_of[a] == joint_of[b] else "disabled in the SRDF")
                if exact_a and exact_b:
                    raise InactivePairError(
                        f"robot pair ({a!r}, {b!r}) is not an active collision pair: {why}")
                res.exclude(a, b, why)
    return res


def resolve_environment_pairs(
    robot_index: GeometryIndex, env_index: GeometryIndex, requests: Iterable[PairRequest]
) -> Resolution:
    """Expand (robot spec, environment spec) requests into (robot geometry, shape name) pairs."""
    res = Resolution()
    for req in requests:
        if isinstance(req, str) or len(req) != 2:
            raise WbcvfiError(f"an environment pair request must be (robot names, shape names), got {req!r}")
        robot_side, _ = robot_index.expand(req[0])
        env_side, _ = env_index.expand(req[1])
        for a in robot_side:
            for b in env_side:
                res.add(a, b)
    return res
