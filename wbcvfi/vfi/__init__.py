"""VFI layer: distance functions, environment primitives, first/second-order VFI rows (thesis ch. 3-4).

Data flow: kinematics -> :mod:`~wbcvfi.vfi.distances` (robot primitives vs. :mod:`~wbcvfi.vfi.obstacles`)
-> :class:`~wbcvfi.vfi.types.DistanceTerms` -> :mod:`~wbcvfi.vfi.rows` (A u <= b) -> QP.
"""

from wbcvfi.vfi.distances import DistancePair, RobotPrimitive, SUPPORTED_PAIRS, distance_terms
from wbcvfi.vfi.obstacles import (
    Obstacle, PrimitiveState, SinusoidalLinearObstacle, StaticObstacle, TrajectoryObstacle,
    line_state, plane_state, point_state,
)
from wbcvfi.vfi.lemma import LemmaCheck, LemmaWarning, check_lemma_4_1, check_terms
from wbcvfi.vfi.rows import SafeDistance, VFIRows, first_order_rows, second_order_rows, stack_vfi_rows
from wbcvfi.vfi.types import DistanceTerms, Jet, concatenate

__all__ = [
    "DistancePair", "DistanceTerms", "Jet", "Obstacle", "PrimitiveState", "RobotPrimitive",
    "SUPPORTED_PAIRS", "SinusoidalLinearObstacle", "StaticObstacle", "TrajectoryObstacle",
    "concatenate", "distance_terms", "line_state", "plane_state", "point_state",
    "LemmaCheck", "LemmaWarning", "check_lemma_4_1", "check_terms",
    "SafeDistance", "VFIRows", "first_order_rows", "second_order_rows", "stack_vfi_rows",
]
