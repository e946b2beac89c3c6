# Pot 3's offset ramps at 1 count/s for 6 s (a worn track): the firmware cannot see it;
# the pivot settles off by the drift, (t - 1 s) x 1 count/s / K_C = 0.264 deg per second,
# and every setpoint stays inside the soft limits (crab).
name: fault_pot_drift_crab
duration_s: 8.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
events:
  - {t_s: 1.0, fault: pot_drift, wheel: 3, duration_s: 6.0, counts_per_s: 1.0}
expect:
  flags_never: [pot_fault_3, stall_3]
