rosbag2_bagfile_information:
  compression_format: zstd
  compression_mode: file
  custom_data:
    pivotrig.joy_map: xbox
  duration:
    nanoseconds: 149997137000
  files:
  - duration:
      nanoseconds: 149997137000
    message_count: 7500
    path: match_150s.mcap.zstd
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 7500
  relative_file_paths:
  - match_150s.mcap.zstd
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 7500
    topic_metadata:
      name: /joy
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Joy
      type_description_hash: 
        RIHS01_0d356c79cad3401e35ffeb75a96a96e08be3ef896b8b83841d73e890989372c5
  version: 9
