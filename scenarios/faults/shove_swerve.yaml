# The chassis pushed 0.1 m, 10 deg at 1 s: the path error is measured (swerve).
name: fault_shove_swerve
duration_s: 3.0
firmware: {mode: swerve, telemetry_hz: 200}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: 0.0, y: 0.5}
  - {t_s: 1.0, x: -0.5, y: 0.3, r: 0.3}
  - {t_s: 2.0, x: -0.5, y: 0.3, r: 0.3}
  - {t_s: 2.0, x: 0.2, y: 0.5}
events:
  - {t_s: 1.0, fault: shove, dx_m: 0.1, dy_m: -0.05, dyaw_deg: 10}
