# Pot 2 freezes as the stick turns: the pivot no longer moves the pot, so it stalls (crab).
name: fault_pot_stuck_crab
duration_s: 3.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: pot_stuck, wheel: 2, duration_s: 1.2}
expect:
  flags_seen: [stall_2]
