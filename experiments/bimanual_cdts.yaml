experiment: bimanual_cdts
thesis: "§6.1.3, Fig. 6.8-6.10"
description: >
  Talos torso (2) + both arms (7 + 7), velocity control (3.1) in the cooperative dual task space
  (Adorno 2011, §4.5.1): both hands hold one object, whose bottom (0.12 m below the absolute frame)
  is brought down to the table (point-plane task on the absolute frame, eta = 0.36, lambda = 0.01)
  while the relative pose of the hands is held in every case (J_rel q_dot = 0). QP has no inequality
  rows; CQP keeps the object within phi_safe = 0.3 rad of the vertical (tilt cone on the absolute
  frame's x axis, the thesis's footnote), the sixteen joints inside their limits (line-angle cones)
  and the grippers' real geometry above the table top.
robot: talos_bimanual
initial:   # left arm as in cup_on_table, right arm its mirror image: hands at (0.40, +-0.30, 1.00)
  q: [0.0, 0.0, -0.292, 0.534, -0.26, -1.186, 0.454, -0.25, -0.477, 0.292, -0.534, 0.26, -1.186, -0.454, 0.25, -0.477]
cdts:
  frames:
    - gripper_left_base_link
    - {frame: gripper_right_base_link, rotation: {axis: [0, 0, 1], angle: 3.141592653589793}}  # x up, like the left
time: {dt: 0.01, duration: 15.0}
controller:
  type: velocity
  eta: 0.36
  damping: 0.01
  vfi_eta: 1.0
task:
  type: point_plane
  frame: cdts_absolute
  offset: [-0.12, 0.0, 0.0]          # the held object's bottom
  plane: table
  distance: 0.0
obstacles:
  table: {kind: plane, motion: {type: static, position: [0.5, 0.0, 0.75]}, normal: [0, 0, 1]}
  table_top: {motion: {type: static, position: [0.6, 0.0, 0.725]}, shape: {type: box, size: [0.8, 1.4, 0.05]}}
equalities:
  hold_grasp: {type: cdts_relative_pose}
constraints:
  tilt: {type: tilt_cone, frame: cdts_absolute, axis: x, reference: [0, 0, 1], phi_safe: 0.3}
  joint_limit: {type: joint_limit_cones}
  hands_table:
    type: coal
    environment_pairs: [["gripper_left*", table_top], ["gripper_right*", table_top]]
    d_safe: 0.005
    influence: 0.05   # broad phase: rows active within 5 cm of d_safe (farther pairs: exact distance, no derivatives)
cases:
  qp: {label: "QP (relative pose held, no inequality rows)", constraints: none}
  cqp: {label: "CQP (relative pose held, all constraints)"}
