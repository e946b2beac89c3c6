# Snake, x-bias (orientation 1, front N), the note's table: 1.5 s straight ahead, then a
# steady right turn at x = 0.5 (range 15: theta = 22.5 deg, R = (L/2) cot(theta) = 16.9 in).
name: snake_x
duration_s: 5.0
firmware:
  mode: snake
  orientation: 1
  lft: 1
  steering: table
plant:
  seed: 3
  pot_noise_counts: 0.0
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.2}
  - {t_s: 1.5, x: 0.0, y: 0.2}
  - {t_s: 1.5, x: 0.5, y: 0.2}
expect:
  max_abs_angle_deg: 135
  settle: {tol_deg: 2.0, within_s: 0.5}
  turn_radius: {x: 0.5, tol_frac: 0.03}
  odom_final: {x_m: [0.4, 3.0], yaw_deg: [-360, -90]}
  flags_never: [arc_limit]
