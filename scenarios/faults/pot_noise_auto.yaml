# Pot 1 noise raised to 6 counts: the filter's gate copes; tracking error measured (auto).
name: fault_pot_noise_auto
duration_s: 3.0
firmware: {mode: auto, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: pot_noise, wheel: 1, duration_s: 1.2, sigma_counts: 6}
expect:
  flags_never: [pot_fault_1, stall_1]
