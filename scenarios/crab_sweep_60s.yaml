# A minute of crab driving: slow sweeps of the stick around the full circle
# (every direction, reversals with hysteresis) and steps. bench/rtf times it.
name: crab_sweep_60s
duration_s: 60.0
firmware: {mode: crab, orientation: 1, lft: 1, steering: table}
plant: {seed: 7}
joystick:
  # x = -sin(phi), y = cos(phi): phi from 0 to 360 deg in 20 s, then back
  - {t_s: 0.0, x: 0.0, y: 0.8}
  - {t_s: 2.5, x: -0.566, y: 0.566}
  - {t_s: 5.0, x: -0.8, y: 0.0}
  - {t_s: 7.5, x: -0.566, y: -0.566}
  - {t_s: 10.0, x: 0.0, y: -0.8}
  - {t_s: 12.5, x: 0.566, y: -0.566}
  - {t_s: 15.0, x: 0.8, y: 0.0}
  - {t_s: 17.5, x: 0.566, y: 0.566}
  - {t_s: 20.0, x: 0.0, y: 0.8}
  - {t_s: 22.5, x: 0.566, y: 0.566}
  - {t_s: 25.0, x: 0.8, y: 0.0}
  - {t_s: 27.5, x: 0.566, y: -0.566}
  - {t_s: 30.0, x: 0.0, y: -0.8}
  - {t_s: 32.5, x: -0.566, y: -0.566}
  - {t_s: 35.0, x: -0.8, y: 0.0}
  - {t_s: 37.5, x: -0.566, y: 0.566}
  - {t_s: 40.0, x: 0.0, y: 0.8}
  - {t_s: 45.0, x: 0.0, y: 0.8}
  - {t_s: 45.0, x: -1.0, y: 0.0}
  - {t_s: 50.0, x: -1.0, y: 0.0}
  - {t_s: 50.0, x: 0.0, y: 0.0}
  - {t_s: 52.0, x: 0.0, y: 0.0}
  - {t_s: 52.0, x: 0.3, y: -0.9}
expect:
  max_abs_angle_deg: 135
