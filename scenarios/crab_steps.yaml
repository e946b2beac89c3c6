# Crab mode: steps of the stick from straight ahead to full left (90 deg),
# full right (-90 deg), then to directions the pivots cannot reach directly
# (rear-left, 135 deg: reversed to -45 deg; straight back: reversed to 0).
name: crab_steps
duration_s: 12.0
firmware:
  mode: crab
  orientation: 1
  lft: 1
  steering: table
plant:
  seed: 1
  pot_noise_counts: 0.0
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.6}
  - {t_s: 2.0, x: 0.0, y: 0.6}
  - {t_s: 2.0, x: -0.6, y: 0.0}    # full left: alpha = +90
  - {t_s: 4.0, x: -0.6, y: 0.0}
  - {t_s: 4.0, x: 0.6, y: 0.0}     # full right: alpha = -90
  - {t_s: 6.0, x: 0.6, y: 0.0}
  - {t_s: 6.0, x: -0.5, y: -0.5}   # rear-left, 135 deg: reversed
  - {t_s: 8.0, x: -0.5, y: -0.5}
  - {t_s: 8.0, x: 0.0, y: -0.6}    # straight back: reversed at 0
  - {t_s: 10.0, x: 0.0, y: -0.6}
  - {t_s: 10.0, x: 0.0, y: 0.6}    # forward again
expect:
  max_abs_angle_deg: 135
  settle: {tol_deg: 2.0, within_s: 0.5}
  steady_error_deg: 0.5
  drive_crab: {tol: 0.02}
