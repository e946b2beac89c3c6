# Steering motor 3 at 30 % torque: slower, not a stall (snake).
name: fault_steer_weak_snake
duration_s: 3.0
firmware: {mode: snake, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: steer_weak, wheel: 3, duration_s: 1.2, scale: 0.3}
expect:
  flags_never: [stall_3]
