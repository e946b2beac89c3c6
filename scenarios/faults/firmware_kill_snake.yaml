# The firmware is killed mid-run; the rig restarts it and goes on (snake). The
# restarted firmware waits for the stick at neutral (1.5 s) before any motor moves.
name: fault_firmware_kill_snake
duration_s: 3.0
on_firmware_loss: restart
firmware: {mode: snake, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 1.5, x: -0.5, y: 0.3}
  - {t_s: 1.5, x: 0.0, y: 0.0}
  - {t_s: 1.6, x: 0.0, y: 0.0}
  - {t_s: 1.6, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: firmware_kill}
