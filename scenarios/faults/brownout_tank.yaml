# A brown-out at 1.5 s (tank) while turning: the firmware resets with its storage
# kept and waits for the sticks at neutral (2.0 s) before any motor moves.
name: fault_brownout_tank
duration_s: 3.0
firmware: {mode: tank, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.3, y: 0.5}
  - {t_s: 2.0, x: 0.3, y: 0.5}
  - {t_s: 2.0, x: 0.0, y: 0.0}
  - {t_s: 2.2, x: 0.0, y: 0.0}
  - {t_s: 2.2, x: 0.3, y: 0.5}
events:
  - {t_s: 1.0, param: {STEER_KP: 2.5}}
  - {t_s: 1.5, fault: brownout}
