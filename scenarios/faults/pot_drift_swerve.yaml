# Pot 3 offset ramps at 1 count/s: undetectable; error grows 1/K_C rad per s (swerve).
name: fault_pot_drift_swerve
duration_s: 3.0
firmware: {mode: swerve, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3, r: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3, r: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: pot_drift, wheel: 3, duration_s: 1.2, counts_per_s: 1.0}
expect:
  flags_never: [pot_fault_3, stall_3]
