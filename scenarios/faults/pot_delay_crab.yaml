# Pot 1 readings 10 ms late: not detected, the loop stays stable (20 ms makes it
# oscillate: see pot_delay_swerve) (crab).
name: fault_pot_delay_crab
duration_s: 3.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: pot_delay, wheel: 1, duration_s: 1.2, ms: 10}
expect:
  flags_never: [pot_fault_1]
