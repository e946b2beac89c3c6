# Pivot 2 binds (30 % of the command eaten by friction) (crab).
name: fault_pivot_bind_crab
duration_s: 3.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: pivot_bind, wheel: 2, duration_s: 1.2, friction: 0.3}
expect:
  flags_never: [stall_2]
