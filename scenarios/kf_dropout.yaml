# A broken wiper on wheel 2: its pot reads the low rail (0 counts) for 1 s, then
# recovers. The firmware must flag pot_fault_2, stop the drive, hold the other pivots,
# and resume once the readings are valid again.
name: kf_dropout
duration_s: 6.0
firmware:
  mode: crab
  orientation: 1
  lft: 1
  telemetry_hz: 200
plant:
  seed: 5
  pot_noise_counts: 3.0
  pot_dropouts:
    - {wheel: 2, t_s: 2.0, duration_s: 1.0, rail: low}
joystick:
  - {t_s: 0.0, x: -0.3464, y: 0.6}   # 30 deg left, driving
expect:
  max_abs_angle_deg: 135
  flags_seen: [pot_fault_2]
  flags_never: [pot_fault_1, pot_fault_3, pot_fault_4]
