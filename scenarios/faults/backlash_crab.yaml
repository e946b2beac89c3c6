# 4 degrees of play between steering motor 4 and its pivot (crab).
name: fault_backlash_crab
duration_s: 3.0
firmware: {mode: crab, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: backlash, wheel: 4, duration_s: 1.2, deg: 4}
