# A brown-out at 2 s (crab) with the stick held at 0.6 forward: the firmware resets
# and boots again at once, its storage kept (STEER_KP, set at 1 s, is reloaded); the
# rig goes on. No motor moves until the stick is back at neutral (2.5 s); driving
# resumes from 2.8 s.
name: fault_brownout_crab
duration_s: 4.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.6}
  - {t_s: 2.5, x: 0.0, y: 0.6}
  - {t_s: 2.5, x: 0.0, y: 0.0}
  - {t_s: 2.8, x: 0.0, y: 0.0}
  - {t_s: 2.8, x: 0.0, y: 0.6}
events:
  - {t_s: 1.0, param: {STEER_KP: 2.5}}
  - {t_s: 2.0, fault: brownout}
