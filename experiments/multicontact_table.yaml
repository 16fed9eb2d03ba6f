experiment: multicontact_table
thesis: "§6.2, Table 6.2, Fig. 6.13-6.16"
description: >
  Talos humanoid (free-flyer base, 34 DOF), velocity control (3.1) with first-order VFIs: the right hand
  must touch a ball that is out of reach while the CoM projection stays inside the support polygon
  (4.62) and both feet stay where they are (4.58)-(4.59). Steps of Table 6.2: I. contact - put the left
  hand flat on the table inside a target region (plane-plane task (4.55)); II. maximise the support
  polygon area (task A with eta < 0, the hand sliding on the table (4.61)); III. try the task - bring
  the right hand to the ball, the hand contact held fixed (4.60). Cases: the task alone, contact then
  task, and contact, area and task.
robot: talos
initial: {q: half_sitting}
time: {dt: 0.02, duration: 40.0}
controller:
  type: velocity
  eta: 1.0
  damping: 0.05
  vfi_eta: 1.0
  relax: {weight: 1000.0}   # an infeasible step relaxes the target-region rows (not safety rows), reported
obstacles:
  table: {kind: plane, motion: {type: static, position: [0.45, 0.4, 0.65]}, normal: [0, 0, 1]}
  table_top: {motion: {type: static, position: [0.55, 0.45, 0.625]}, shape: {type: box, size: [0.4, 0.5, 0.05]}}
  ball: {motion: {type: static, position: [1.49, -0.1, 0.9]}, shape: {type: sphere, radius: 0.04}, collision: false}
support:
  feet: [left_sole_link, right_sole_link]
  foot_size: [0.2, 0.12]
  contacts: {left_hand: gripper_left_fingertip_1_link}
equalities:
  left_foot: {type: fixed_frame, frame: left_sole_link}
  right_foot: {type: fixed_frame, frame: right_sole_link}
  hand_fixed: {type: fixed_frame, frame: gripper_left_base_link, hold: phase}   # (4.60), where the hand is
  hand_sliding: {type: sliding_plane, frame: gripper_left_base_link, axis: z}   # (4.61)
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
    influence: 0.05   # broad phase: rows active within 5 cm of d_safe (farther pairs: exact distance, no derivatives)
phases:
  contact:        # Step I
    task: {type: plane_plane, frame: gripper_left_base_link, offset: [0, 0, -0.16], axis: z, plane: table}
    eta: 0.9
    damping: 0.05
    constraints: [com, region_1, region_2, region_3, region_4, hand_table, torso_right_arm, joint_limit, legs]
    equalities: [left_foot, right_foot]
    until_error: 0.002
    max_duration: 15.0
  maximize_area:  # Step II
    task: {type: support_area}
    eta: -0.5
    damping: 0.1
    contacts: [left_hand]
    constraints: [com, region_1, region_2, region_3, region_4, torso_right_arm, joint_limit, legs]
    equalities: [left_foot, right_foot, hand_sliding]
    max_duration: 5.0
  try_task:       # Step III, the hand contact held
    goal: true
    task: {type: point_point, frame: gripper_right_base_link, offset: [0, 0, -0.16], obstacle: ball, distance: 0.04}
    eta: 1.0
    damping: 0.08
    contacts: [left_hand]
    constraints: [com, torso_right_arm, joint_limit, legs]
    equalities: [left_foot, right_foot, hand_fixed]
    until_error: 0.002
    stall: {window: 2.0, tolerance: 0.001}   # less than 1 mm of progress in 2 s: the attempt failed
    max_duration: 15.0
  try_task_alone: # Step III without a hand contact (the robot tries straight away)
    goal: true
    task: {type: point_point, frame: gripper_right_base_link, offset: [0, 0, -0.16], obstacle: ball, distance: 0.04}
    eta: 1.0
    damping: 0.08
    constraints: [com, torso_right_arm, joint_limit, legs]
    equalities: [left_foot, right_foot]
    until_error: 0.002
    stall: {window: 2.0, tolerance: 0.001}
    max_duration: 15.0
  try_task_sliding:  # state 4 of Fig. 4.13: the hand contact relaxed to sliding (4.61) while trying
    goal: true
    task: {type: point_point, frame: gripper_right_base_link, offset: [0, 0, -0.16], obstacle: ball, distance: 0.04}
    eta: 1.0
    damping: 0.08
    contacts: [left_hand]
    constraints: [com, region_1, region_2, region_3, region_4, torso_right_arm, joint_limit, legs]
    equalities: [left_foot, right_foot, hand_sliding]
    until_error: 0.002
    stall: {window: 2.0, tolerance: 0.001}
    max_duration: 15.0
  reset:          # between attempts of the strategy: back to the initial posture, feet held
    task: {type: posture, q: initial}
    eta: 1.0
    damping: 0.05
    constraints: [com, torso_right_arm, joint_limit, legs]
    equalities: [left_foot, right_foot]
    until_error: 0.02
    max_duration: 10.0
cases:
  task_only: {label: "try the task", phases: [try_task_alone]}
  contact_task: {label: "contact, then the task", phases: [contact, try_task]}
  contact_area_task: {label: "contact, area, then the task", phases: [contact, maximize_area, try_task]}
  strategy:       # the state machine of Fig. 4.13: each failed attempt moves to the next state
    label: "strategy of Fig. 4.13"
    phases: [try_task_alone, reset, contact, try_task, maximize_area, try_task, try_task_sliding]
