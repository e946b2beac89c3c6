# Tank, y-bias (orientation 2, front E, pivots outboard at +-90 deg) with LFT -1 (robot and
# firmware both wired the other way): straight along -y of the body, then a left turn.
name: tank_y
duration_s: 4.0
firmware:
  mode: tank
  orientation: 2
  lft: -1
  steering: table
plant:
  seed: 8
  pot_noise_counts: 0.0
  lft: -1
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.4}
  - {t_s: 2.0, x: 0.0, y: 0.4}
  - {t_s: 2.0, x: -0.3, y: 0.4}
expect:
  max_abs_angle_deg: 135
  settle: {tol_deg: 2.0, within_s: 0.5}
  odom_final: {y_m: [-6.0, -1.0], yaw_deg: [20, 720]}
  flags_never: [arc_limit]
