# Joystick link lost for 1 s while driving: drive stops within FS_LINK_MS,
# pivots hold; once back, drive resumes only after the sticks were near zero.
name: fault_link_loss
duration_s: 5.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.6}
  - {t_s: 3.5, x: 0.0, y: 0.6}
  - {t_s: 3.5, x: 0.0, y: 0.0}
  - {t_s: 4.0, x: 0.0, y: 0.0}
  - {t_s: 4.0, x: 0.0, y: 0.6}
events:
  - {t_s: 2.0, fault: mavlink_drop, duration_s: 1.0}
expect:
  flags_seen: [link_loss, throttle_wait]
  odom_final: {y_m: [-0.05, 0.05]}
