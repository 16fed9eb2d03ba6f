"""The robot catalogue: names -> builders, :func:`load_robot` and :func:`catalogue`.

Built robots are cached per (name, options); callers always get an independent copy.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from wbcvfi.errors import UnknownNameError
from wbcvfi.robots import chain, erd, mobile
from wbcvfi.robots.robot import Robot


@dataclass(frozen=True)
class CatalogueEntry:
    """What :func:`catalogue` reports about a robot, without loading it.

    ``nq``/``nv`` are for the default options; ``n_constraints`` is the number of velocity
    constraint rows, so the robot has ``dof = nv - n_constraints`` degrees of freedom.
    """

    description: str
    nq: int
    nv: int
    n_constraints: int = 0

    @property
    def dof(self) -> int:
        """Degrees of freedom (nv minus constraint rows)."""
        return self.nv - self.n_constraints


_BUILDERS: dict[str, tuple[Callable[..., Robot], CatalogueEntry]] = {
    "ur5": (erd.ur5, CatalogueEntry("Universal Robots UR5, fixed base", 6, 6)),
    "panda": (erd.panda, CatalogueEntry("Franka Emika Panda arm, fingers locked", 7, 7)),
    "talos_upper_body": (erd.talos_upper_body, CatalogueEntry("Talos torso (2) + left arm (7), fixed base", 9, 9)),
    "talos_bimanual": (erd.talos_bimanual, CatalogueEntry("Talos torso (2) + both arms (7 + 7), fixed base", 16, 16)),
    "talos": (erd.talos, CatalogueEntry("Talos humanoid, free-flyer root (6) + 28 joints, head/grippers locked", 35, 34)),
    "mobile_holonomic_ur5": (mobile.mobile_holonomic_ur5,
                             CatalogueEntry("UR5 on a holonomic base (x, y, yaw)", 9, 9)),
    "mobile_diffdrive_ur5": (mobile.mobile_diffdrive_ur5,
                             CatalogueEntry("UR5 on a differential-drive base (rolling constraint)", 9, 9, 1)),
    "mobile_diffdrive_talos_bimanual": (mobile.mobile_diffdrive_talos_bimanual,
                                        CatalogueEntry("Talos torso + both arms on a differential-drive base", 19, 19, 1)),
    "chain": (chain.build_chain, CatalogueEntry("N-DOF serial chain built in code (option n, default 50)", 50, 50)),
}


def robot_names() -> list[str]:
    """Names accepted by :func:`load_robot`, in catalogue order."""
    return list(_BUILDERS)


def catalogue() -> dict[str, CatalogueEntry]:
    """name -> :class:`CatalogueEntry` (description and sizes), without loading any model."""
    return {name: entry for name, (_, entry) in _BUILDERS.items()}


def robot_options(name: str) -> dict[str, Any]:
    """The options :func:`load_robot` accepts for robot ``name``, with their default values."""
    builder = _builder(name)
    return {p.name: p.default for p in inspect.signature(builder).parameters.values()}


def _builder(name: str) -> Callable[..., Robot]:
    if name not in _BUILDERS:
        raise UnknownNameError("robot", name, _BUILDERS, where="the robot catalogue")
    return _BUILDERS[name][0]


@functools.lru_cache(maxsize=32)
def _build_cached(name: str, options: tuple[tuple[str, Any], ...]) -> Robot:
    return _builder(name)(**dict(options))


def load_robot(name: str, **options: Any) -> Robot:
    """Load catalogue robot ``name`` (see :func:`catalogue`); e.g. ``load_robot("chain", n=10)``.

    Raises :class:`UnknownNameError` for an unknown robot or option (listing the valid ones).
    The returned :class:`Robot` is a fresh copy: mutating it does not affect later loads.
    """
    valid = robot_options(name)
    for key in options:
        if key not in valid:
            where = f"load_robot({name!r})" + ("" if valid else " (this robot takes no options)")
            raise UnknownNameError("option", key, valid, where=where)
    merged = {**valid, **options}
    try:
        cached = _build_cached(name, tuple(sorted(merged.items())))
    except TypeError as exc:  # unhashable option value: build uncached
        if "unhashable" not in str(exc):
            raise
        return _builder(name)(**merged)
    return cached.copy()
