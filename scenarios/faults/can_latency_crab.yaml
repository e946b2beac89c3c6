# CAN frames 3-5 ms late both ways: not detected, the loop stays stable (10-20 ms
# makes it oscillate: see can_latency_swerve) (crab).
name: fault_can_latency_crab
duration_s: 3.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: can_latency, duration_s: 1.2, ms: 3, jitter_ms: 2}
