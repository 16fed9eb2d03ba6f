"""Construction helpers of :class:`~wbcvfi.engine.controller.Controller`: the dynamics of torque control and the
unactuated base of a free-flyer robot."""

from __future__ import annotations

from typing import Any

from wbcvfi.control.controllers import DQGPDynamics, PinocchioDynamics
from wbcvfi.errors import ShapeError

__all__ = ["dynamics_of", "free_flyer_nv"]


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
