# CAN frames 10-20 ms late both ways: not detected; the pivot loop oscillates
# (measured), the pivots stay inside the soft limits, the interlock holds drive (swerve).
name: fault_can_latency_swerve
duration_s: 3.0
firmware: {mode: swerve, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3, r: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3, r: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: can_latency, duration_s: 1.2, ms: 10, jitter_ms: 10}
