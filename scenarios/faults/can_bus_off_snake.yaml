# Bus off for the fault window: a CAN loss, every motor zero (snake).
name: fault_can_bus_off_snake
duration_s: 3.0
firmware: {mode: snake, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: can_bus_off, duration_s: 1.2}
expect:
  flags_seen: [can_loss]
