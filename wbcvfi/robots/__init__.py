"""Robot catalogue: example-robot-data robots, reduced models, mobile bases, N-DOF chain, DH builder.

>>> from wbcvfi.robots import load_robot
>>> robot = load_robot("ur5")
>>> robot.nv, robot.key_frames["tool"]
(6, 'tool0')
"""

from wbcvfi.robots.build import inertia_from_parameters
from wbcvfi.robots.catalogue import CatalogueEntry, catalogue, load_robot, robot_names, robot_options
from wbcvfi.robots.chain import build_chain
from wbcvfi.robots.dh import robot_from_dh, robot_from_dh_file
from wbcvfi.robots.mobile import RollingConstraint
from wbcvfi.robots.robot import Robot, VelocityConstraint
from wbcvfi.robots.sources import ModelFileError, erd_file, erd_share_dir

__all__ = [
    "CatalogueEntry",
    "ModelFileError",
    "Robot",
    "RollingConstraint",
    "VelocityConstraint",
    "build_chain",
    "catalogue",
    "erd_file",
    "erd_share_dir",
    "inertia_from_parameters",
    "load_robot",
    "robot_from_dh",
    "robot_from_dh_file",
    "robot_names",
    "robot_options",
]
