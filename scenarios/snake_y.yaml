# Snake, y-bias (orientation 2, front E: the robot drives along -y of the body frame with
# the pivots outboard), continuous steering: straight, then a right turn at x = 0.6
# (theta = 32.4 deg, L = 10 in across the long axis: R = 5 cot(theta) = 7.9 in).
name: snake_y
duration_s: 5.0
firmware:
  mode: snake
  orientation: 2
  lft: 1
  steering: continuous
plant:
  seed: 4
  pot_noise_counts: 0.0
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.2}
  - {t_s: 1.5, x: 0.0, y: 0.2}
  - {t_s: 1.5, x: 0.6, y: 0.2}
expect:
  max_abs_angle_deg: 135
  settle: {tol_deg: 2.0, within_s: 0.5}
  turn_radius: {x: 0.6, tol_frac: 0.03}
  odom_final: {y_m: [-3.0, -0.5], yaw_deg: [-720, -90]}
  flags_never: [arc_limit]
