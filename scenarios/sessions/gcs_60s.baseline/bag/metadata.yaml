rosbag2_bagfile_information:
  compression_format: zstd
  compression_mode: file
  custom_data:
    pivotrig.mode: crab
    pivotrig.run: '{"duration_s": 59.963549, "events": [{"data": {"mode": "swerve",
      "value": 5}, "kind": "mode", "t_s": 20.012303}, {"data": {"mode": "crab", "value":
      1}, "kind": "mode", "t_s": 42.012004}], "firmware": {"lft": 1, "mode": "crab",
      "orientation": 1, "params": {}, "rate_hz": 200, "steering": "table", "telemetry_hz":
      50}, "firmware_params": {}, "joy_hz": 10, "plant": {"drive_max_mps": 3.0, "drive_tau_s":
      0.08, "hard_stop_deg": 140.0, "initial_angle_deg": [0.0, 0.0, 0.0, 0.0], "lft":
      null, "motor_timeout_s": 0.1, "physics_hz": 1000, "pivot_deadband": 0.02, "pivot_max_rate_rads":
      12.0, "pivot_tau_s": 0.03, "pot_drift_counts_per_s": [0.0, 0.0, 0.0, 0.0], "pot_dropouts":
      [], "pot_gain_error": [0.0, 0.0, 0.0, 0.0], "pot_noise_counts": 0.0, "pot_offset_counts":
      [0.0, 0.0, 0.0, 0.0], "pot_spike_counts": 100.0, "pot_spike_prob": 0.0, "seed":
      0, "track_in": 10.0, "wheel_base_in": 14.0}, "plant_lft": 1, "rate_hz": 200,
      "replay": {"joy_map": "rig", "joy_map_option": null, "joystick_messages": 1500,
      "kind": "tlog", "mode_events": 2, "mode_option": null, "params": {}, "session":
      "/work/main/scenarios/sessions/gcs_60s.tlog", "start_mode": "crab", "topic":
      "MANUAL_CONTROL"}, "scenario": {"expect": {"max_abs_angle_deg": 135.0}, "name":
      "gcs_60s", "path": "/work/main/scenarios/sessions/gcs_60s.tlog"}, "target":
      "sitl", "telemetry_hz": 50}'
  duration:
    nanoseconds: 59965000000
  files:
  - duration:
      nanoseconds: 59965000000
    message_count: 17035
    path: bag.mcap.zstd
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 17035
  relative_file_paths:
  - bag.mcap.zstd
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 2016
    topic_metadata:
      name: /joy
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Joy
      type_description_hash: 
        RIHS01_0d356c79cad3401e35ffeb75a96a96e08be3ef896b8b83841d73e890989372c5
  - message_count: 2999
    topic_metadata:
      name: /pivot/setpoint
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 2999
    topic_metadata:
      name: /pivot/estimate
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 2999
    topic_metadata:
      name: /pivot/truth
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 2999
    topic_metadata:
      name: /drive/command
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 2999
    topic_metadata:
      name: /robot/odom
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 24
    topic_metadata:
      name: /diagnostics
      offered_qos_profiles: []
      serialization_format: cdr
      type: diagnostic_msgs/msg/DiagnosticArray
      type_description_hash: 
        RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
  version: 9
