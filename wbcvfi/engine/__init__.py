"""The control engine: library tasks and constraints, evaluated compiled, solved by one verified QP.

``Controller(robot, mode=..., task=..., constraints=[...]).step(q, v, t)`` is the path that the experiment
runner, the benchmarks and Python users all run (see :mod:`wbcvfi.engine.controller`).
"""

from wbcvfi.engine.controller import MODES, Controller
from wbcvfi.engine.items import (
    CoalConstraint,
    Constraint,
    DistanceConstraint,
    DistanceTask,
    ExternalConstraint,
    ExternalTask,
    JointLimitCones,
    Monitor,
    PositionTask,
    Task,
    TiltCone,
)
from wbcvfi.engine.limits import JointLimits
from wbcvfi.engine.qp import BACKENDS, JetQP, RowParameters
from wbcvfi.engine.realtime import CollectBetweenSteps

__all__ = ["Controller", "MODES", "Task", "PositionTask", "DistanceTask", "ExternalTask", "Constraint",
           "DistanceConstraint", "TiltCone", "JointLimitCones", "CoalConstraint", "ExternalConstraint", "Monitor",
           "JointLimits", "JetQP", "RowParameters", "BACKENDS", "CollectBetweenSteps"]
