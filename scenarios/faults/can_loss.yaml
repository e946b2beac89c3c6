# CAN lost for 0.5 s: every motor command zero within FS_CAN_MS; the plant's
# motor controllers stop by themselves 100 ms after their last command.
name: fault_can_loss
duration_s: 4.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.6}
events:
  - {t_s: 2.0, fault: can_drop, duration_s: 0.5}
expect:
  flags_seen: [can_loss]
