# Pot 4 reads 10 % steep: the pivot settles at setpoint / 1.1 (crab).
name: fault_pot_gain_crab
duration_s: 3.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: pot_gain, wheel: 4, duration_s: 1.2, gain: 1.1}
expect:
  flags_never: [pot_fault_4, stall_4]
