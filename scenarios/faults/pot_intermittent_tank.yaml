# Pot 2's connector opens for short random windows: each is a pot fault (tank).
name: fault_pot_intermittent_tank
duration_s: 3.0
firmware: {mode: tank, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: pot_intermittent, wheel: 2, duration_s: 1.2, rate_hz: 4, window_ms: 30}
expect:
  flags_seen: [pot_fault_2]
