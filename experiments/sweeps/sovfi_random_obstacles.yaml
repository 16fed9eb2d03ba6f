sweep: sovfi_random_obstacles
description: >
  Randomised UR5 moving-obstacle scenes of §4.1 (torque control, |q_ddot| <= 30 rad/s^2): the ball's
  path, speed and timing, the target, d_safe and the SOVFI gains are drawn per scene. The ball is
  sent through the target: it passes within `miss` of it at time t_cross, coming from `approach` m
  away along its motion axis, so every scene is dangerous without the VFI. It crosses the target
  sideways (the axis is mostly tangential about the base axis, tilted up or down), so it is never
  aimed at the fixed base and shoulder, which cannot get out of its way. Every arm link is
  protected against the ball (coal rows, wrist_3_link added to the base's pairs). Gains satisfy Lemma 4.1
  (eta_d^2 > 4 eta_p, with eta_d = ratio * 2 sqrt(eta_p), ratio > 1). Cases: no VFI, obstacle
  assumed static (beta_res = 0), full SOVFI.
base: ../sovfi_dynamic_obstacle.yaml
cases: [no_vfi, static_assumption, sovfi]
samples: 1000
seed: 20261217
set:
  time.duration: 2.0
  constraints.arm_ball.environment_pairs:
    [[upper_arm_link, ball], [forearm_link, ball], [wrist_1_link, ball], [wrist_2_link, ball], [wrist_3_link, ball]]
vars:
  r: {dist: uniform, low: 0.3, high: 0.6}          # target: horizontal distance from the base axis [m]
  phi: {dist: uniform, low: -3.14159, high: 3.14159}   # target azimuth [rad]
  z: {dist: uniform, low: 0.1, high: 0.6}          # target height [m]
  side: {dist: choice, values: [-1.0, 1.0]}        # the ball crosses clockwise or anticlockwise
  tilt: {dist: uniform, low: -0.7, high: 0.7}      # vertical part of the motion axis
  dir: {dist: unit_vector}                         # random part of the ball's motion axis
  t_cross: {dist: uniform, low: 0.6, high: 1.5}    # when the ball passes the target [s]
  approach: {dist: uniform, low: 0.45, high: 0.9}  # how far the ball starts from that point [m]
  miss: {dist: uniform, low: [-0.05, -0.05, -0.05], high: [0.05, 0.05, 0.05]}   # its path's offset [m]
  ratio: {dist: uniform, low: 1.05, high: 2.0}     # eta_d / (2 sqrt(eta_p)) > 1 (Lemma 4.1)
parameters:
  task.target: {dist: derived, expr: "[r * cos(phi), r * sin(phi), z]"}
  # tangential about the base axis (p = start - s(t) axis): the ball passes the target, not the base
  obstacles.ball.motion.axis: {dist: derived, expr: "unit(side * [-sin(phi), cos(phi), 0.0] + [0.0, 0.0, tilt] + 0.25 * dir)"}
  obstacles.ball.motion.b: {dist: uniform, low: 0.0, high: 0.3}              # [m]
  obstacles.ball.motion.omega: {dist: log_uniform, low: 0.5, high: 1.5}      # [rad/s]
  # s(t_cross) = b sin^2(w t_cross) + a t_cross = approach: a in ~[0.1, 1.5] m/s, peak speed a + b w <= ~1.95 m/s
  obstacles.ball.motion.a:
    dist: derived
    expr: "(approach - obstacles.ball.motion.b * sin(obstacles.ball.motion.omega * t_cross) ** 2) / t_cross"
  obstacles.ball.motion.start: {dist: derived, expr: "task.target + miss + approach * obstacles.ball.motion.axis"}
  constraints.ee_ball.d_safe: {dist: uniform, low: 0.15, high: 0.30}         # [m]
  constraints.ee_ball.eta_p: {dist: log_uniform, low: 2.0, high: 40.0}       # [1/s^2]
  constraints.ee_ball.eta_d: {dist: derived, expr: "ratio * 2 * sqrt(constraints.ee_ball.eta_p)"}   # [1/s]
  constraints.arm_ball.eta_p: {dist: derived, expr: "constraints.ee_ball.eta_p"}
  constraints.arm_ball.eta_d: {dist: derived, expr: "constraints.ee_ball.eta_d"}
report:
  tolerance: 0.001          # [m]: the discretisation tolerance (Euler steps of dt = 2 ms)
  margin: [ee_ball, arm_ball]   # the margin to the ball (violations count on every row, self-collision too)
  speed_of: ball
  gains: [constraints.ee_ball.eta_p, constraints.ee_ball.eta_d, constraints.ee_ball.d_safe]
