experiment: multicontact_wall
thesis: "§6.2, Fig. 6.17-6.19"
description: >
  The second multi-contact example of §6.2: as multicontact_table, but the left hand's contact is with a
  wall in front of the robot (plane x = 0.6 m, target region on it). Here the contact alone lets the right
  hand reach the ball; maximising the support-polygon area first leads to a worse configuration, and
  relaxing the hand contact to a sliding one (4.61) while trying recovers (Fig. 6.17-6.18). The strategy
  case runs the state machine of Fig. 4.13 (Fig. 6.19).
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
  wall: {kind: plane, motion: {type: static, position: [0.6, 0.4, 1.0]}, normal: [-1, 0, 0]}
  wall_box: {motion: {type: static, position: [0.625, 0.45, 1.0]}, shape: {type: box, size: [0.05, 0.7, 1.2]}}
  ball: {motion: {type: static, position: [1.3, -0.4, 1.0]}, shape: {type: sphere, radius: 0.04}, collision: false}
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
  region_1: {type: point_plane, safety: false, robot: {frame: gripper_left_base_link, offset: [0, 0, -0.16]}, plane: {point: [0, 0.15, 0], normal: [0, 1, 0]}, d_safe: 0.0}
  region_2: {type: point_plane, safety: false, robot: {frame: gripper_left_base_link, offset: [0, 0, -0.16]}, plane: {point: [0, 0.65, 0], normal: [0, -1, 0]}, d_safe: 0.0}
  region_3: {type: point_plane, safety: false, robot: {frame: gripper_left_base_link, offset: [0, 0, -0.16]}, plane: {point: [0, 0, 0.8], normal: [0, 0, 1]}, d_safe: 0.0}
  region_4: {type: point_plane, safety: false, robot: {frame: gripper_left_base_link, offset: [0, 0, -0.16]}, plane: {point: [0, 0, 1.3], normal: [0, 0, -1]}, d_safe: 0.0}
  hand_wall: {type: point_plane, robot: {frame: gripper_left_base_link, offset: [0, 0, -0.16]}, plane: wall, d_safe: 0.0}
  torso_right_arm:
    type: point_line
    robot: {frame: [arm_right_4_link, gripper_right_base_link]}
    line: {frame: torso_2_link, axis: z}
    d_safe: 0.07
  joint_limit: {type: joint_limit_cones}
  legs:     # real geometry: legs apart, arms off the pelvis and torso, body off the wall
    type: coal
    environment_pairs: [["leg_*", wall_box], ["torso_*", wall_box], ["arm_right_*", wall_box], ["arm_left_[1-5]_link", wall_box], ["head_*", wall_box], [rgbd_link, wall_box]]
    self_pairs: [["leg_left_*", "leg_right_*"], ["arm_*_[3-7]_link", base_link], ["arm_*_[2-7]_link", torso_2_link], ["arm_*_[4-7]_link", torso_1_link], ["gripper_*", base_link], ["gripper_*", "torso_*"],
                 ["arm_*_[3-7]_link", "leg_*_[3-4]_link"], ["gripper_*_base_link", "leg_*_[3-4]_link"]]
    d_safe: 0.01
    influence: 0.05   # broad phase: rows active within 5 cm of d_safe (farther pairs: exact distance, no derivatives)
phases:
  contact:        # Step I: the hand flat on the wall
    task: {type: plane_plane, frame: gripper_left_base_link, offset: [0, 0, -0.16], axis: z, plane: wall}
    eta: 0.9
    damping: 0.05
    constraints: [com, region_1, region_2, region_3, region_4, hand_wall, torso_right_arm, joint_limit, legs]
    equalities: [left_foot, right_foot]
    until_error: 0.002
    max_duration: 15.0
  maximize_area:  # Step I: the hand flat on the wallI
    task: {type: support_area}
    eta: -0.5
    damping: 0.1
    contacts: [left_hand]
    constraints: [com, region_1, region_2, region_3, region_4, torso_right_arm, joint_limit, legs]
    equalities: [left_foot, right_foot, hand_sliding]
    max_duration: 5.0
  try_task:       # Step I: the hand flat on the wallII, the hand contact held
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
  try_task_alone: # Step I: the hand flat on the wallII without a hand contact (the robot tries straight away)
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
  contact_area_sliding_task: {label: "contact, area, then the task with the contact relaxed", phases: [contact, maximize_area, try_task_sliding]}
  strategy:       # the state machine of Fig. 4.13: each failed attempt moves to the next state
    label: "strategy of Fig. 4.13"
    phases: [try_task_alone, reset, contact, try_task, maximize_area, try_task, try_task_sliding]
