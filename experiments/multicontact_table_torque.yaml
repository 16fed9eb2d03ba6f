experiment: multicontact_table_torque
thesis: "§6.2, Table 6.2, Fig. 6.13-6.16 at torque level (the thesis stayed at velocity level)"
description: >
  multicontact_table with torque control on the ABA plant: Talos (free-flyer base, 34 DOF) with the
  base unactuated. The acceleration QP (3.3) holds the contacts as equalities at acceleration level,
  J a = -J_dot v - 2 g J v - g^2 e (feet (4.58)-(4.59), the hand contact (4.60); Baumgarte rate g), and
  the CoM projection inside the support polygon by second-order rows (4.62') with the moving edges;
  tau = P (M a + n) gives no base wrench: the contact forces carry the robot. The plant is Pinocchio's
  constrained forward dynamics with the same contacts held rigidly (bilateral; frames' LOCAL
  Jacobians). Steps as in the velocity experiment: I. put the left hand flat on the table inside the
  target region (plane-plane task (4.55)); III. bring the right hand to the ball with the hand contact
  held. Cases: the task alone, and contact then the task.
robot: talos
initial: {q: half_sitting}
time: {dt: 0.01, duration: 20.0}
controller:
  type: torque
  kp: 1.0
  kd: 2.0
  damping: 0.05
  vfi_eta_d: 4.0
  vfi_eta_p: 3.0    # Lemma 4.1: eta_d^2 > 4 eta_p
  floating_base: unactuated
  acceleration_bounds: 20.0       # (3.4): |q_dot_i| kept near ||e||, the null space does not drift
  acceleration_bounds_g: norm
  relax: {weight: 1000.0}
obstacles:
  table: {kind: plane, motion: {type: static, position: [0.45, 0.4, 0.65]}, normal: [0, 0, 1]}
  table_top: {motion: {type: static, position: [0.55, 0.45, 0.625]}, shape: {type: box, size: [0.4, 0.5, 0.05]}}
  ball: {motion: {type: static, position: [1.49, -0.1, 0.9]}, shape: {type: sphere, radius: 0.04}, collision: false}
support:
  feet: [left_sole_link, right_sole_link]
  foot_size: [0.2, 0.12]
  contacts: {left_hand: gripper_left_fingertip_1_link}
equalities:
  left_foot: {type: fixed_frame, frame: left_sole_link, gain: 0.0}
  right_foot: {type: fixed_frame, frame: right_sole_link, gain: 0.0}
  hand_fixed: {type: fixed_frame, frame: gripper_left_base_link, hold: phase, gain: 0.0}   # (4.60)
constraints:
  com: {type: com_support, margin: 0.02}
  region_1: {type: point_plane, safety: false, robot: {frame: gripper_left_base_link, offset: [0, 0, -0.16]}, plane: {point: [0.35, 0, 0], normal: [1, 0, 0]}, d_safe: 0.0}
  region_2: {type: point_plane, safety: false, robot: {frame: gripper_left_base_link, offset: [0, 0, -0.16]}, plane: {point: [0.7, 0, 0], normal: [-1, 0, 0]}, d_safe: 0.0}
  region_3: {type: point_plane, safety: false, robot: {frame: gripper_left_base_link, offset: [0, 0, -0.16]}, plane: {point: [0, 0.25, 0], normal: [0, 1, 0]}, d_safe: 0.0}
  region_4: {type: point_plane, safety: false, robot: {frame: gripper_left_base_link, offset: [0, 0, -0.16]}, plane: {point: [0, 0.65, 0], normal: [0, -1, 0]}, d_safe: 0.0}
  hand_table: {type: point_plane, robot: {frame: gripper_left_base_link, offset: [0, 0, -0.16]}, plane: table, d_safe: 0.0}
  torso_right_arm:
    type: point_line
    robot: {frame: [arm_right_4_link, gripper_right_base_link]}
    line: {frame: torso_2_link, axis: z}
    d_safe: 0.07
  joint_limit: {type: joint_limit_cones}
  legs:     # real geometry: legs apart and off the table, arms off the pelvis
    type: coal
    environment_pairs: [["leg_*", table_top]]
    self_pairs: [["leg_left_*", "leg_right_*"], ["arm_*_[3-7]_link", base_link], ["arm_*_[2-7]_link", torso_2_link], ["arm_*_[4-7]_link", torso_1_link], ["gripper_*", base_link], ["gripper_*", "torso_*"],
                 ["arm_*_[3-7]_link", "leg_*_[3-4]_link"], ["gripper_*_base_link", "leg_*_[3-4]_link"]]
    d_safe: 0.01
    influence: 0.05
  fingers:  # the left fingertips off the table top while the hand comes down (it arrives flat, fingers above)
    type: coal
    environment_pairs: [["gripper_left_fingertip_*", table_top]]
    d_safe: 0.002
    influence: 0.05
phases:
  contact:        # Step I
    task: {type: plane_plane, frame: gripper_left_base_link, offset: [0, 0, -0.16], axis: z, plane: table}
    constraints: [com, region_1, region_2, region_3, region_4, hand_table, torso_right_arm, joint_limit, legs, fingers]
    equalities: [left_foot, right_foot]
    until_error: 0.002
    max_duration: 12.0
  try_task:       # Step III, the hand contact held
    goal: true
    task: {type: point_point, frame: gripper_right_base_link, offset: [0, 0, -0.16], obstacle: ball, distance: 0.04}
    contacts: [left_hand]
    constraints: [com, torso_right_arm, joint_limit, legs]
    equalities: [left_foot, right_foot, hand_fixed]
    until_error: 0.002
    stall: {window: 2.0, tolerance: 0.001}
    max_duration: 12.0
  try_task_alone: # Step III without a hand contact
    goal: true
    task: {type: point_point, frame: gripper_right_base_link, offset: [0, 0, -0.16], obstacle: ball, distance: 0.04}
    constraints: [com, torso_right_arm, joint_limit, legs]
    equalities: [left_foot, right_foot]
    until_error: 0.002
    stall: {window: 2.0, tolerance: 0.001}
    max_duration: 12.0
cases:
  task_only: {label: "try the task", phases: [try_task_alone]}
  contact_task: {label: "contact, then the task", phases: [contact, try_task]}
