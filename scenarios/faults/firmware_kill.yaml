# The firmware process is killed at 3 s (as a crash or brown-out would): the rig
# detects it and (on_firmware_loss: restart) restarts it and goes on;
# params set before (STEER_KP) survive the restart through storage.
name: fault_firmware_kill
duration_s: 5.0
on_firmware_loss: restart
firmware: {mode: crab}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
events:
  - {t_s: 1.0, param: {STEER_KP: 2.5}}
  - {t_s: 3.0, fault: firmware_kill}
