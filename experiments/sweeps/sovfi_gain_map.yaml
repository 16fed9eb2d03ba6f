sweep: sovfi_gain_map
description: >
  Where does Lemma 4.1's boundary lie against what is measured? The SOVFI gains eta_p x eta_d of
  the ball rows (ee_ball and arm_ball) run over a grid both inside (eta_d^2 > 4 eta_p) and outside the
  lemma's gain condition, each grid point in `samples` randomised UR5 moving-obstacle scenes (the
  scenes of sovfi_random_obstacles: the ball sent sideways through the target). The heat map is the rate of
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
  r: {dist: uniform, low: 0.3, high: 0.6}
  phi: {dist: uniform, low: -3.14159, high: 3.14159}
  z: {dist: uniform, low: 0.1, high: 0.6}
  side: {dist: choice, values: [-1.0, 1.0]}
  tilt: {dist: uniform, low: -0.7, high: 0.7}
  dir: {dist: unit_vector}
  t_cross: {dist: uniform, low: 0.6, high: 1.5}
  approach: {dist: uniform, low: 0.45, high: 0.9}
  miss: {dist: uniform, low: [-0.05, -0.05, -0.05], high: [0.05, 0.05, 0.05]}
parameters:
  constraints.ee_ball.eta_p: {dist: grid, low: 1.0, high: 64.0, num: 7, log: true}   # [1/s^2]
  constraints.ee_ball.eta_d: {dist: grid, values: [1.0, 2.0, 4.0, 8.0, 16.0, 32.0]}   # [1/s]
  constraints.arm_ball.eta_p: {dist: derived, expr: "constraints.ee_ball.eta_p"}
  constraints.arm_ball.eta_d: {dist: derived, expr: "constraints.ee_ball.eta_d"}
  task.target: {dist: derived, expr: "[r * cos(phi), r * sin(phi), z]"}
  obstacles.ball.motion.axis: {dist: derived, expr: "unit(side * [-sin(phi), cos(phi), 0.0] + [0.0, 0.0, tilt] + 0.25 * dir)"}
  obstacles.ball.motion.b: {dist: uniform, low: 0.0, high: 0.3}
  obstacles.ball.motion.omega: {dist: log_uniform, low: 0.5, high: 1.5}
  obstacles.ball.motion.a:
    dist: derived
    expr: "(approach - obstacles.ball.motion.b * sin(obstacles.ball.motion.omega * t_cross) ** 2) / t_cross"
  obstacles.ball.motion.start: {dist: derived, expr: "task.target + miss + approach * obstacles.ball.motion.axis"}
  constraints.ee_ball.d_safe: {dist: uniform, low: 0.15, high: 0.30}
report:
  tolerance: 0.001
  margin: [ee_ball, arm_ball]
  speed_of: ball
  gains: [constraints.ee_ball.eta_p, constraints.ee_ball.eta_d]
  heatmap: {x: constraints.ee_ball.eta_p, y: constraints.ee_ball.eta_d, case: sovfi, boundary: lemma_4_1}
