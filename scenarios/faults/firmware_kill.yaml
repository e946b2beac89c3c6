# The firmware process is killed at 3 s (as a crash would) while the stick is held
# at 0.7 forward: the rig detects it and (on_firmware_loss: restart) restarts it and
# goes on; params set before (STEER_KP) survive the restart through storage. No lurch:
# the restarted firmware commands no motor until the stick is back at neutral (3.5 s),
# then drives again (from 3.8 s).
name: fault_firmware_kill
duration_s: 5.0
on_firmware_loss: restart
firmware: {mode: crab}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.7}
  - {t_s: 3.5, x: 0.0, y: 0.7}
  - {t_s: 3.5, x: 0.0, y: 0.0}
  - {t_s: 3.8, x: 0.0, y: 0.0}
  - {t_s: 3.8, x: 0.0, y: 0.7}
events:
  - {t_s: 1.0, param: {STEER_KP: 2.5}}
  - {t_s: 3.0, fault: firmware_kill}
