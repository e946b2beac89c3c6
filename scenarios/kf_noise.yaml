# Pot noise sigma = 3 counts: the Kalman filter must hold the pivots on their
# setpoints (tracking RMS < 0.5 deg) with an estimate much better than the raw pot
# (< 0.4x its error RMS). Crab mode, straight ahead, then a step to 30 deg left.
name: kf_noise
duration_s: 8.0
firmware:
  mode: crab
  orientation: 1
  lft: 1
  telemetry_hz: 200    # every control step: chatter and RMS figures need them all
plant:
  seed: 41
  pot_noise_counts: 3.0
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.6}
  - {t_s: 4.0, x: 0.0, y: 0.6}
  - {t_s: 4.0, x: -0.3464, y: 0.6}   # atan2(0.3464, 0.6) = 30 deg
expect:
  max_abs_angle_deg: 135
  settle: {tol_deg: 2.0, within_s: 0.5}
  steady_error_deg: 2.0
