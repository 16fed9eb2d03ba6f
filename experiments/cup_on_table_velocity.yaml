experiment: cup_on_table_velocity
thesis: "§6.1.1, Fig. 6.1-6.2, Table 6.1 (first row)"
description: >
  Talos torso (2) + left arm (7), velocity control (3.1): bring the cup held in the left hand down
  to the table (task: point-plane distance of the cup bottom, eta = 0.36, lambda = 0.01). QP has no
  constraints; CQP keeps the cup within phi_safe = 0.1 rad of the vertical (tilt cone, the gripper x
  axis is the cup centreline), the hand inside four lateral planes (d_safe = 0.01 m) so the table can
  only be reached from above, the arm away from the torso line (d_safe = 0.07 m), the nine joints
  inside their limits (line-angle cones, Fig. 4.6) and the hand's real geometry above the table top.
robot: talos_upper_body
initial:
  q: [0.0, 0.0, -0.292, 0.534, -0.26, -1.186, 0.454, -0.25, -0.477]   # hand at (0.40, 0.30, 1.00), cup upright
time: {dt: 0.01, duration: 15.0}
controller:
  type: velocity
  eta: 0.36
  damping: 0.01
  vfi_eta: 1.0
task:
  type: point_plane
  frame: gripper_left_base_link
  offset: [-0.12, 0.0, 0.0]          # the cup bottom, 12 cm below the gripper along the cup axis
  plane: table
  distance: 0.0
obstacles:
  table: {kind: plane, motion: {type: static, position: [0.5, 0.3, 0.75]}, normal: [0, 0, 1]}
  table_top: {motion: {type: static, position: [0.6, 0.3, 0.725]}, shape: {type: box, size: [0.8, 1.2, 0.05]}}
constraints:
  tilt: {type: tilt_cone, frame: gripper_left_base_link, axis: x, reference: [0, 0, 1], phi_safe: 0.1}
  plane_1: {type: point_plane, robot: {frame: gripper_left_base_link}, plane: {point: [0.30, 0, 0], normal: [1, 0, 0]}, d_safe: 0.01}
  plane_2: {type: point_plane, robot: {frame: gripper_left_base_link}, plane: {point: [0.55, 0, 0], normal: [-1, 0, 0]}, d_safe: 0.01}
  plane_3: {type: point_plane, robot: {frame: gripper_left_base_link}, plane: {point: [0, 0.18, 0], normal: [0, 1, 0]}, d_safe: 0.01}
  plane_4: {type: point_plane, robot: {frame: gripper_left_base_link}, plane: {point: [0, 0.42, 0], normal: [0, -1, 0]}, d_safe: 0.01}
  torso_arm:
    type: point_line
    robot: {frame: [arm_left_4_link, gripper_left_base_link]}   # elbow or hand, whichever is closer (§4.3)
    line: {frame: torso_2_link, axis: z}
    d_safe: 0.07
  joint_limit: {type: joint_limit_cones}
  hand_table:
    type: coal
    environment_pairs: [["gripper_left*", table_top], [arm_left_7_link, table_top]]
    d_safe: 0.005
    influence: 0.05   # broad phase: rows active within 5 cm of d_safe (farther pairs: exact distance, no derivatives)
cases:
  qp: {label: "QP (no constraints)", constraints: none}
  cqp: {label: "CQP (all constraints)"}
