experiment: bimanual_cdts_torque
thesis: "§6.1.3 (Fig. 6.8-6.10) at torque level; the thesis stayed at velocity level"
description: >
  bimanual_cdts with torque control: acceleration QP (3.3), tau = n + M a (3.7) on Pinocchio's forward
  dynamics (ABA). The held object's bottom (0.12 m below the CDTS absolute frame) is brought down to
  the table (point-plane task on the absolute frame, k_p = 1, k_d = 2); the hands' relative pose is held
  at acceleration level, J_rel a = -J_rel_dot v - 2 g J_rel v - g^2 e_rel (Baumgarte, g = 10 1/s), in
  every case. The absolute frame's terms use its Jacobian derivative J_abs_dot (engine/cdts.py,
  (CD.1)-(CD.4)). QP has no inequality rows; CQP keeps the object within phi_safe = 0.3 rad of the
  vertical (second-order tilt cone on the absolute frame's x axis), the sixteen joints inside their
  limits and the grippers' real geometry above the table top.
robot: talos_bimanual
initial:   # as bimanual_cdts: hands at (0.40, +-0.30, 1.00)
  q: [0.0, 0.0, -0.292, 0.534, -0.26, -1.186, 0.454, -0.25, -0.477, 0.292, -0.534, 0.26, -1.186, -0.454, 0.25, -0.477]
cdts:
  frames:
    - gripper_left_base_link
    - {frame: gripper_right_base_link, rotation: {axis: [0, 0, 1], angle: 3.141592653589793}}  # x up, like the left
time: {dt: 0.01, duration: 8.0}
controller:
  type: torque
  kp: 1.0
  kd: 2.0
  damping: 0.01
  vfi_eta_d: 2.5     # Lemma 4.1: eta_d^2 > 4 eta_p
  vfi_eta_p: 1.0
  dynamics: pinocchio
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
  hold_grasp: {type: cdts_relative_pose, gain: 10.0}
constraints:
  tilt: {type: tilt_cone, frame: cdts_absolute, axis: x, reference: [0, 0, 1], phi_safe: 0.3}
  joint_limit: {type: joint_limit_cones}
  hands_table:
    type: coal
    environment_pairs: [["gripper_left*", table_top], ["gripper_right*", table_top]]
    d_safe: 0.005
    influence: 0.05
cases:
  qp: {label: "QP (relative pose held, no inequality rows)", constraints: none}
  cqp: {label: "CQP (relative pose held, all constraints)"}
