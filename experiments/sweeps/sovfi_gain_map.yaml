sweep: sovfi_gain_map
description: >
  Where does Lemma 4.1's boundary lie against what is measured? The SOVFI gains eta_p x eta_d of
  the ball rows (ee_ball and arm_ball) run over a grid both inside (eta_d^2 > 4 eta_p) and outside the
  lemma's gain condition, each grid point in `samples` randomised UR5 moving-obstacle scenes (the
  scenes of sovfi_random_obstacles: the ball sent sideways through the target at 0.5-2 m/s peak speed,
  never within 0.392 m of the shoulder centre). The heat map is the rate of
  violations beyond the tolerance, with the lemma's boundary eta_d = 2 sqrt(eta_p) drawn over it.
base: ../sovfi_dynamic_obstacle.yaml
cases: [sovfi]
samples: 5                # scenes per grid point: 7 x 6 x 5 = 210 samples
seed: 4101
set:
  time.duration: 2.0
  constraints.arm_ball.environment_pairs:
    [[upper_arm_link, ball], [forearm_link, ball], [wrist_1_link, ball], [wrist_2_link, ball], [wrist_3_link, ball]]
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
parameters:
  constraints.ee_ball.eta_p: {dist: grid, low: 1.0, high: 64.0, num: 7, log: true}   # [1/s^2]
  constraints.ee_ball.eta_d: {dist: grid, values: [1.0, 2.0, 4.0, 8.0, 16.0, 32.0]}   # [1/s]
  constraints.arm_ball.eta_p: {dist: derived, expr: "constraints.ee_ball.eta_p"}
  constraints.arm_ball.eta_d: {dist: derived, expr: "constraints.ee_ball.eta_d"}
  task.target: {dist: derived, expr: "[0.0, 0.0, 0.089159] + rho * radial"}
  # perpendicular to target - S: the path's closest approach to S is at the target (+ miss)
  obstacles.ball.motion.axis: {dist: derived, expr: "unit(sideways - dot(sideways, radial) * radial)"}
  obstacles.ball.motion.omega: {dist: log_uniform, low: 0.5, high: 1.5}      # [rad/s]
  # speed s_dot = a + b w sin(2 w t) >= (1 - 2 beta) speed > 0; its peak a + b w = speed is reached at
  # t = pi / (4 w) <= 1.6 s, within the 2 s run
  obstacles.ball.motion.b: {dist: derived, expr: "beta * speed / obstacles.ball.motion.omega"}   # [m]
  obstacles.ball.motion.a: {dist: derived, expr: "(1.0 - beta) * speed"}                        # [m/s]
  obstacles.ball.motion.start: {dist: derived, expr: "task.target + miss + approach * obstacles.ball.motion.axis"}
  constraints.ee_ball.d_safe: {dist: uniform, low: 0.15, high: 0.30}
report:
  tolerance: 0.001
  margin: [ee_ball, arm_ball]
  speed_of: ball
  gains: [constraints.ee_ball.eta_p, constraints.ee_ball.eta_d]
  heatmap: {x: constraints.ee_ball.eta_p, y: constraints.ee_ball.eta_d, case: sovfi, boundary: lemma_4_1}
