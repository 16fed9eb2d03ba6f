experiment: sovfi_dynamic_obstacle
thesis: "§4.1, Fig. 4.2-4.3"
description: >
  UR5 under torque control moves its end-effector to a target while a ball falls through its way,
  p_s(t) = p_s(0) - (b sin^2(w t) + a t) * axis. A safe sphere of d_safe = 0.22 m around the
  end-effector is kept by a second-order VFI (squared point-point distance). Cases: no VFI (I),
  obstacle assumed static (II, the residual beta_res dropped), full SOVFI (III). The motion axis is
  illegible in the thesis OCR; we chose the world z axis (the ball falls).
robot: ur5
time: {dt: 0.002, duration: 6.0}
controller:
  type: torque
  kp: 16.0          # task gains [1/s^2], [1/s]: kd^2 > 4 kp (non-oscillatory)
  kd: 8.0
  damping: 0.01
  dynamics: pinocchio
  acceleration_limit: 30.0   # actuator capacity [rad/s^2]
  relax: {weight: 1.0e6}   # safety rows are never relaxed for the task: if they cannot all hold, the engine brakes (task given up, violation minimised, reported)
task: {type: position, frame: tool0, target: [0.12, 0.33, 0.45]}
obstacles:
  ball:
    motion: {type: sinusoidal_linear, start: [0.23, 0.24, 0.8], a: 0.1, b: 0.2, omega: 0.6, axis: [0, 0, 1]}
    shape: {type: sphere, radius: 0.15}
constraints:
  ee_ball:
    type: point_point
    robot: {frame: tool0}
    obstacle: ball
    d_safe: 0.22
    eta_d: 8.0     # Lemma 4.1: eta_d^2 - 4 eta_p > 0
    eta_p: 4.0
  arm_ball:        # beyond the thesis: the arm's real geometry (convex hulls, coal) vs the ball
    type: coal
    environment_pairs: [[upper_arm_link, ball], [forearm_link, ball], [wrist_1_link, ball], [wrist_2_link, ball]]
    d_safe: 0.03
    influence: 0.15
    eta_d: 8.0
    eta_p: 4.0
  self_collision:  # the arm's active self pairs (SRDF-filtered), real geometry
    type: coal
    self_pairs: all
    d_safe: 0.01
    influence: 0.05  # rows are active within 5 cm of d_safe
    eta_d: 20.0    # stiffer than ee_ball: the curvature term J_dot q_dot of link pairs is large when the
    eta_p: 50.0    # arm moves fast, and eta_p * d_tilde must exceed it for the row to stay feasible
cases:
  no_vfi: {label: "I: no VFI", constraints: none}
  static_assumption:
    label: "II: obstacle assumed static"
    set: {constraints.ee_ball.use_residual: false, constraints.arm_ball.use_residual: false}
  sovfi: {label: "III: SOVFI"}
