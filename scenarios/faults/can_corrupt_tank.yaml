# 2 bits flipped in 30 % of pot frames: out-of-range frames rejected and counted (tank).
name: fault_can_corrupt_tank
duration_s: 3.0
firmware: {mode: tank, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: can_corrupt, duration_s: 1.2, bits: 2, pct: 30}
