# Automobile, y-bias (orientation 4, front W: drives along +y of the body frame), table:
# straight, then the hardest right turn (x = 1). Unlimited it would ask the outside-front
# pivot for 55 deg beyond its outboard centre (145 deg); the firmware limits the turn to
# the smallest reachable radius (outside front at the 130 deg soft limit, R_a = 4.92 in)
# and flags arc_limit.
name: auto_y
duration_s: 5.0
firmware:
  mode: auto
  orientation: 4
  lft: 1
  steering: table
plant:
  seed: 6
  pot_noise_counts: 0.0
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.2}
  - {t_s: 1.5, x: 0.0, y: 0.2}
  - {t_s: 1.5, x: 1.0, y: 0.2}
expect:
  max_abs_angle_deg: 135
  settle: {tol_deg: 2.0, within_s: 0.5}
  turn_radius: {x: 1.0, tol_frac: 0.03}
  odom_final: {y_m: [0.5, 3.0], yaw_deg: [-2000, -90]}
  flags_seen: [arc_limit]
