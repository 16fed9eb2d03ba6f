# UR5 as standard Denavit-Hartenberg parameters (Universal Robots' published values).
# Load with wbcvfi.robots.robot_from_dh_file("models/ur5_dh.yaml").
# Frame "base" of this model is the URDF frame "base" of ur5_robot.urdf and frame "tool" is
# its "tool0": tests/test_dh.py checks that forward kinematics agree to 1e-9.
# Inertias are not given here (the builder then uses placeholders): kinematics only.
name: ur5_dh
convention: standard
joint_types: RRRRRR
# theta_offset [rad], d [m], a [m], alpha [rad]
rows:
  - [0.0, 0.089159, 0.0, 1.5707963267948966]
  - [0.0, 0.0, -0.425, 0.0]
  - [0.0, 0.0, -0.39225, 0.0]
  - [0.0, 0.10915, 0.0, 1.5707963267948966]
  - [0.0, 0.09465, 0.0, -1.5707963267948966]
  - [0.0, 0.0823, 0.0, 0.0]
position_limits:  # rad
  - [-6.283185307179586, 6.283185307179586]
  - [-6.283185307179586, 6.283185307179586]
  - [-3.141592653589793, 3.141592653589793]
  - [-6.283185307179586, 6.283185307179586]
  - [-6.283185307179586, 6.283185307179586]
  - [-6.283185307179586, 6.283185307179586]
velocity_limits: [3.15, 3.15, 3.15, 3.2, 3.2, 3.2]  # rad/s
effort_limits: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]  # N m
