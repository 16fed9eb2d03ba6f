"""Construction helpers of :class:`~wbcvfi.engine.controller.Controller`: the dynamics of torque control and the
unactuated base of a free-flyer robot."""

from __future__ import annotations

from typing import Any

import numpy as np

from wbcvfi.control.controllers import DQGPDynamics, PinocchioDynamics
from wbcvfi.engine import plan
from wbcvfi.errors import ShapeError

__all__ = ["dynamics_of", "free_flyer_nv", "RowReports"]


class RowReports:
    """The controller's reports of its last step's enforced rows (from ``_rowmap``: the parts' layout and jets)."""

    _rowmap: tuple[list, list]

    @property
    def last_row_jets(self) -> dict[str, np.ndarray]:
        """The enforced constraints' QP rows' jets (k, 3 + n) at the last step, by constraint name (views)."""
        return dict(self._row_entries(1))

    @property
    def last_row_names(self) -> dict[str, list[str]]:
        """The enforced constraints' QP rows' names at the last step, by constraint name."""
        return dict(self._row_entries(2))

    def _row_entries(self, what: int) -> list[tuple[str, Any]]:
        out = []
        meta, row_jets = self._rowmap
        for part, cj in zip(meta, row_jets):
            if type(part) is plan.Block:
                out += [(nm, cj[a:b] if what == 1 else names) for (nm, a, b), names in zip(part.parts, part.names)]
            else:
                out.append((part[0], cj if what == 1 else part[1]))
        return out


def dynamics_of(spec: Any, model: Any) -> Any:
    """(M, n) of torque control: "pinocchio" (default), "dqgp" or an object with ``mass_and_bias(q, v)``."""
    if spec is None or spec == "pinocchio":
        return PinocchioDynamics(model)
    if spec == "dqgp":
        return DQGPDynamics(model)
    if hasattr(spec, "mass_and_bias"):
        return spec
    raise ShapeError(f"dynamics must be 'pinocchio', 'dqgp' or an object with mass_and_bias(q, v); got {spec!r}")


def free_flyer_nv(model: Any) -> int:
    """6: the velocity coordinates of a free-flyer root joint (the unactuated base); else a ShapeError."""
    if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
        raise ShapeError("unactuated_base: the model's root joint is not a free-flyer")
    return 6
