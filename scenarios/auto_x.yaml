# Automobile, x-bias (orientation 1), continuous steering: straight, then a left turn at
# x = -0.5 (theta = 22.5 deg, ICR on the rear axle at R_a = L cot(theta) = 33.8 in).
name: auto_x
duration_s: 5.0
firmware:
  mode: auto
  orientation: 1
  lft: 1
  steering: continuous
plant:
  seed: 5
  pot_noise_counts: 0.0
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.3}
  - {t_s: 1.5, x: 0.0, y: 0.3}
  - {t_s: 1.5, x: -0.5, y: 0.3}
expect:
  max_abs_angle_deg: 135
  settle: {tol_deg: 2.0, within_s: 0.5}
  turn_radius: {x: -0.5, tol_frac: 0.03}
  odom_final: {x_m: [0.5, 5.0], yaw_deg: [45, 360]}
  flags_never: [arc_limit]
