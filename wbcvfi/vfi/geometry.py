"""Coal-backed distances between the robot's real geometry and the environment (public façade).

>>> from wbcvfi.robots import load_robot
>>> from wbcvfi.kinematics import Kinematics
>>> from wbcvfi.vfi import geometry as geo
>>> robot = load_robot("ur5")
>>> ball = geo.sphere("ball", 0.1, [0.4, 0.2, 0.5])
>>> pairs = geo.CollisionPairs(robot, self_pairs="all", environment=[ball])
>>> kin = Kinematics(robot.model).update(robot.q0, 0 * robot.q0)
>>> terms = pairs.distance_terms(kin, t=0.0)        # DistanceTerms, rows coal:<geom1>|<geom2>
>>> geo.check_collisions(robot, robot.q0, [ball])   # exact (mesh) collision check
[]

- :mod:`wbcvfi.vfi.geometry_shapes`: environment shapes (sphere, capsule, box, cylinder,
  halfspace, plane, mesh), static or moving poses, the convex-hull cache;
- :mod:`wbcvfi.vfi.geometry_names`: pair requests by geometry/link names or patterns;
- :mod:`wbcvfi.vfi.geometry_pairs`: :class:`CollisionPairs` (distances, Jacobians, residuals,
  second-order terms; the approximations are documented there);
- :mod:`wbcvfi.vfi.geometry_features`: local features and the normal-rate term κ;
- :mod:`wbcvfi.vfi.geometry_collisions`: :class:`CollisionChecker` / :func:`check_collisions`.
"""

from wbcvfi.vfi.geometry_collisions import Collision, CollisionChecker, check_collisions
from wbcvfi.vfi.geometry_features import Features, curvature_terms, local_shape, plane_bases
from wbcvfi.vfi.geometry_names import InactivePairError
from wbcvfi.vfi.geometry_pairs import CoalQueryWarning, CollisionPairs, PairExcludedWarning, Witnesses, row_name
from wbcvfi.vfi.geometry_shapes import (
    SHAPE_TYPES,
    EnvironmentShape,
    as_se3,
    box,
    capsule,
    convex_hull,
    cylinder,
    halfspace,
    mesh,
    plane,
    shape_from_spec,
    sphere,
)

__all__ = [
    "SHAPE_TYPES",
    "Collision",
    "CollisionChecker",
    "CollisionPairs",
    "EnvironmentShape",
    "Features",
    "InactivePairError",
    "PairExcludedWarning",
    "CoalQueryWarning",
    "Witnesses",
    "as_se3",
    "box",
    "capsule",
    "check_collisions",
    "convex_hull",
    "curvature_terms",
    "cylinder",
    "halfspace",
    "local_shape",
    "mesh",
    "plane",
    "plane_bases",
    "row_name",
    "shape_from_spec",
    "sphere",
]
