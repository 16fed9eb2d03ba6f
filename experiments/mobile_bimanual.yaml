experiment: mobile_bimanual
thesis: "§6.1.3, Fig. 6.8 (right), 6.11-6.12"
description: >
  Talos torso (2) + both arms (7 + 7), legs locked, standing on a differential-drive base (x, y, yaw with
  the no-slip constraint (5.48), 19 coordinates, 18 DOF), velocity control (3.1): both hands hold a ball
  (the CDTS relative pose is held in every case, J_rel q_dot = 0) and the absolute frame is driven to a
  target zone 1.5 m ahead and 1 m to the left (position task, eta = 0.36, lambda = 0.01), which the base
  can only reach by driving and turning (rolling constraint A(q) q_dot = 0 as an equality). QP has no
  inequality rows; CQP keeps the sixteen joints inside their limits (line-angle cones), the hands away
  from the torso line (d_safe = 0.07 m) and the ball level (tilt cone on the absolute frame, 0.3 rad).
robot: mobile_diffdrive_talos_bimanual
initial:   # base at the origin; arms as in bimanual_cdts: hands at (0.35, +-0.30, 1.40)
  q: [0.0, 0.0, 0.0, 0.0, 0.0, -0.292, 0.534, -0.26, -1.186, 0.454, -0.25, -0.477, 0.292, -0.534, 0.26, -1.186, -0.454, 0.25, -0.477]
cdts:
  frames:
    - gripper_left_base_link
    - {frame: gripper_right_base_link, rotation: {axis: [0, 0, 1], angle: 3.141592653589793}}
time: {dt: 0.01, duration: 20.0}
controller:
  type: velocity
  eta: 0.36
  damping: 0.01
  vfi_eta: 1.0
task:
  type: position
  frame: cdts_absolute
  target: [1.85, 1.0, 1.25]          # the target zone (the absolute frame starts at (0.35, 0, 1.40))
equalities:
  hold_ball: {type: cdts_relative_pose}
  no_slip: {type: rolling}
constraints:
  joint_limit: {type: joint_limit_cones}
  torso_left:
    type: point_line
    robot: {frame: [arm_left_4_link, gripper_left_base_link]}
    line: {frame: torso_2_link, axis: z}
    d_safe: 0.07
  torso_right:
    type: point_line
    robot: {frame: [arm_right_4_link, gripper_right_base_link]}
    line: {frame: torso_2_link, axis: z}
    d_safe: 0.07
  tilt: {type: tilt_cone, frame: cdts_absolute, axis: x, reference: [0, 0, 1], phi_safe: 0.3}
cases:
  qp: {label: "QP (ball held, no slip, no inequality rows)", constraints: none}
  cqp: {label: "CQP (ball held, no slip, all constraints)"}
