# Mode and orientation changes that ask for long pivot travel: crab forward, then snake in
# orientation 2 (pivots turn 90 deg to the outboard centres): the drive is held (flag
# drive_interlock) until every pivot is within DRV_HOLD_DEG of its setpoint, then resumes
# along the new front (east, -y of the body frame).
name: mode_switch
duration_s: 4.0
firmware:
  mode: crab
  orientation: 1
  lft: 1
  steering: table
plant:
  seed: 11
  pot_noise_counts: 0.0
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.3}
events:
  - {t_s: 1.0, mode: snake, orientation: 2}
expect:
  max_abs_angle_deg: 135
  settle: {tol_deg: 2.0, within_s: 0.5}
  flags_seen: [drive_interlock]
  flags_never: [arc_limit]
  odom_final: {x_m: [0.5, 1.5], y_m: [-3.0, -0.8], yaw_deg: [-2, 2]}
