# Tank, x-bias, orientation 3 (front S: forward is -x of the body frame, every drive
# motor reversed against orientation 1): straight, then a right turn (x = 0.3).
name: tank_x
duration_s: 4.0
firmware:
  mode: tank
  orientation: 3
  lft: 1
  steering: table
plant:
  seed: 7
  pot_noise_counts: 0.0
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.4}
  - {t_s: 2.0, x: 0.0, y: 0.4}
  - {t_s: 2.0, x: 0.3, y: 0.4}
expect:
  max_abs_angle_deg: 135
  settle: {tol_deg: 2.0, within_s: 0.5}
  odom_final: {x_m: [-6.0, -1.0], yaw_deg: [-720, -20]}
  flags_never: [arc_limit]
