# The joystick link drops: a link loss, drive stopped (snake).
name: fault_mavlink_drop_snake
duration_s: 3.0
firmware: {mode: snake, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: mavlink_drop, duration_s: 1.2}
expect:
  flags_seen: [link_loss]
