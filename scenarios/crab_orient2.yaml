# Crab in orientation 2 (front E): the stick's forward drives the robot along -y of the
# body frame (east), right drives it along -x (south).
name: crab_orient2
duration_s: 4.0
firmware:
  mode: crab
  orientation: 2
  lft: 1
  steering: table
plant:
  seed: 10
  pot_noise_counts: 0.0
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.5}
  - {t_s: 2.0, x: 0.0, y: 0.5}
  - {t_s: 2.0, x: 0.5, y: 0.0}
expect:
  max_abs_angle_deg: 135
  settle: {tol_deg: 2.0, within_s: 0.5}
  drive_crab: {tol: 0.02}
  odom_final: {x_m: [-4.0, -1.0], y_m: [-4.0, -1.0], yaw_deg: [-2, 2]}
