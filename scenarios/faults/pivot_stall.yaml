# Pivot 3 jammed for 2 s while asked to turn 90 deg: once the commanded travel would
# have taken it to the soft limit (or after STALL_MS) its steering motor goes off and
# the stall is reported; clearing the fault lets it go on.
name: fault_pivot_stall
duration_s: 6.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.6}
  - {t_s: 2.0, x: 0.0, y: 0.6}
  - {t_s: 2.0, x: -0.6, y: 0.0}
events:
  - {t_s: 2.0, fault: pivot_stall, wheel: 3, duration_s: 2.0}
  - {t_s: 4.5, command: clear_faults}
expect:
  flags_seen: [stall_3]
  flags_never: [stall_1, stall_2, stall_4]
