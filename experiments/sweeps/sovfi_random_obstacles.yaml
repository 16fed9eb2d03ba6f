sweep: sovfi_random_obstacles
description: >
  Randomised UR5 moving-obstacle scenes of §4.1 (torque control, |q_ddot| <= 30 rad/s^2, joint position,
  velocity and effort limits held): the ball's path, peak speed (0.5-2 m/s) and timing, the target, d_safe
  and the SOVFI gains are drawn per scene. The ball is sent through the target: it passes within `miss`
  of it at time t_cross (0.9-1.5 s, coming from >= 0.45 m away), so every scene is dangerous without the VFI. It never comes near the base and
  shoulder, which cannot get out of its way: the target is 0.5-0.75 m from the shoulder centre
  S = (0, 0, 0.089) and the motion axis is perpendicular to target - S (sideways, tilted up or down),
  so the ball's centre stays >= 0.5 - |miss| >= 0.41 m from S on its whole path. That clears the
  keep-out 0.392 m = 0.212 m (base, shoulder link and the upper arm's joint housing lie within 0.212 m of S
  for every joint angle) + 0.15 m (ball radius) + 0.03 m (the arm's d_safe). An older version aimed the
  ball within 0.30 m of S (its sample 12, kept in tests/test_sweep.py): there the shoulder housing could
  only flee round the base axis ahead of the ball, the pan joint hit its velocity limit (pi rad/s) and the
  upper arm's margin was broken by 22 mm. Every arm link is protected against the ball (coal rows,
  wrist_3_link added to the base's pairs). Gains satisfy Lemma 4.1 (eta_d^2 > 4 eta_p, with
  eta_d = ratio * 2 sqrt(eta_p), ratio > 1). Cases: no VFI, obstacle assumed static (beta_res = 0), full SOVFI.
base: ../sovfi_dynamic_obstacle.yaml
cases: [no_vfi, static_assumption, sovfi]
samples: 1000
seed: 20261217
set:
  time.duration: 2.0
  constraints.arm_ball.environment_pairs:
    [[upper_arm_link, ball], [forearm_link, ball], [wrist_1_link, ball], [wrist_2_link, ball], [wrist_3_link, ball]]
  # every row active from t = 0 (no influence distance), so that Lemma 4.1's hypotheses, checked at t = 0
  # (accept: below), cover the whole run: a row switched on only within 0.15 m (arm) or 0.05 m (self) of its
  # d_safe starts there with whatever closing speed the ball or the fleeing arm has, which can exceed
  # eta_d d_tilde / 2 (the 1,000-sample run with them broke 11 margins, all kept with the rows always on)
  constraints.arm_ball.influence: null
  constraints.self_collision.influence: null
accept:
  lemma_4_1: sovfi   # a draw whose SOVFI rows start outside Lemma 4.1 (the ball at the arm at t = 0) is redrawn
vars:
  rho: {dist: uniform, low: 0.5, high: 0.75}       # target: distance from the shoulder centre S [m]
  phi: {dist: uniform, low: -3.14159, high: 3.14159}   # target azimuth about the base axis [rad]
  el: {dist: uniform, low: 0.05, high: 1.0}        # target elevation seen from S [rad] (height 0.11-0.72 m)
  radial: {dist: derived, expr: "[cos(el) * cos(phi), cos(el) * sin(phi), sin(el)]"}   # unit(target - S)
  side: {dist: choice, values: [-1.0, 1.0]}        # the ball crosses clockwise or anticlockwise
  tilt: {dist: uniform, low: -0.7, high: 0.7}      # vertical part of the motion axis
  dir: {dist: unit_vector}                         # random part of the ball's motion axis
  sideways: {dist: derived, expr: "side * [-sin(phi), cos(phi), 0.0] + [0.0, 0.0, tilt] + 0.25 * dir"}
  speed: {dist: uniform, low: 0.5, high: 2.0}      # the ball's peak speed a + b w [m/s]
  beta: {dist: uniform, low: 0.0, high: 0.3}       # its sinusoidal share b w / (a + b w)
  # when the ball passes the target [s]: in [t_min, 1.5], t_min = max(0.9, 0.45 / a) (the end-effector is
  # near the target by then, so the scene is dangerous without the VFI; the ball starts
  # >= a t_cross >= 0.45 m away, clear of the arm at t = 0)
  t_min: {dist: derived, expr: "max(0.9, 0.45 / ((1.0 - beta) * speed))"}
  u_cross: {dist: uniform, low: 0.0, high: 1.0}
  t_cross: {dist: derived, expr: "t_min + u_cross * (1.5 - t_min)"}
  miss: {dist: uniform, low: [-0.05, -0.05, -0.05], high: [0.05, 0.05, 0.05]}   # its path's offset [m]
  # s(t_cross) = b sin^2(w t_cross) + a t_cross: how far the ball starts from the point it passes [m]
  approach: {dist: derived, expr: "obstacles.ball.motion.b * sin(obstacles.ball.motion.omega * t_cross) ** 2 + obstacles.ball.motion.a * t_cross"}
  ratio: {dist: uniform, low: 1.05, high: 2.0}     # eta_d / (2 sqrt(eta_p)) > 1 (Lemma 4.1)
parameters:
  task.target: {dist: derived, expr: "[0.0, 0.0, 0.089159] + rho * radial"}
  # perpendicular to target - S: the path's closest approach to S is at the target (+ miss)
  obstacles.ball.motion.axis: {dist: derived, expr: "unit(sideways - dot(sideways, radial) * radial)"}
  obstacles.ball.motion.omega: {dist: log_uniform, low: 0.5, high: 1.5}      # [rad/s]
  # speed s_dot = a + b w sin(2 w t) >= (1 - 2 beta) speed > 0; its peak a + b w = speed is reached at
  # t = pi / (4 w) <= 1.6 s, within the 2 s run
  obstacles.ball.motion.b: {dist: derived, expr: "beta * speed / obstacles.ball.motion.omega"}   # [m]
  obstacles.ball.motion.a: {dist: derived, expr: "(1.0 - beta) * speed"}                        # [m/s]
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
