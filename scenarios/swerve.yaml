# Swerve (orientation 1): translate forward while rotating counter-clockwise (r = 0.4),
# then strafe right while rotating clockwise. Wheel states per wheel through the arc rule.
name: swerve
duration_s: 5.0
firmware:
  mode: swerve
  orientation: 1
  lft: 1
  steering: table
plant:
  seed: 9
  pot_noise_counts: 0.0
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.4, r: 0.0}
  - {t_s: 1.0, x: 0.0, y: 0.4, r: 0.0}
  - {t_s: 1.0, x: 0.0, y: 0.4, r: 0.4}
  - {t_s: 3.0, x: 0.0, y: 0.4, r: 0.4}
  - {t_s: 3.0, x: 0.4, y: 0.0, r: -0.4}
expect:
  max_abs_angle_deg: 135
  settle: {tol_deg: 2.0, within_s: 0.5}
  odom_final: {x_m: [0.3, 6.0]}
  flags_never: [arc_limit]
