# No CAN frame either way: a CAN loss (swerve).
name: fault_can_drop_swerve
duration_s: 3.0
firmware: {mode: swerve, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3, r: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3, r: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: can_drop, duration_s: 1.2}
expect:
  flags_seen: [can_loss]
