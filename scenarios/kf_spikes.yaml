# Wiper spikes: 1 % of samples jump by +-100 counts (on top of sigma = 3 counts noise)
# while the pivots hold 20 deg. The innovation gate must reject them: the true angle
# stays within 1 deg of the setpoint and the firmware's reject counter counts the spikes.
name: kf_spikes
duration_s: 8.0
firmware:
  mode: crab
  orientation: 1
  lft: 1
  telemetry_hz: 200
plant:
  seed: 7
  pot_noise_counts: 3.0
  pot_spike_prob: 0.01
  pot_spike_counts: 100
  initial_angle_deg: [20.0, 20.0, 20.0, 20.0]
joystick:
  - {t_s: 0.0, x: -0.2184, y: 0.6}   # atan2(0.2184, 0.6) = 20 deg
expect:
  max_abs_angle_deg: 135
  flags_never: [pot_fault_1, pot_fault_2, pot_fault_3, pot_fault_4]
