# Wheel 2's pot wire breaks for 0.5 s while the stick turns left: that pivot
# stops, drive stops, the other pivots hold; all recover when it reads again.
name: fault_pot_open
duration_s: 4.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.6}
  - {t_s: 2.2, x: 0.0, y: 0.6}
  - {t_s: 2.2, x: -0.6, y: 0.0}
events:
  - {t_s: 2.0, fault: pot_open, wheel: 2, duration_s: 0.5}
expect:
  flags_seen: [pot_fault_2]
  flags_never: [pot_fault_1, pot_fault_3, pot_fault_4]
