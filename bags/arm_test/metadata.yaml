rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    written_by: promp_predictor_ros.bagtools
  duration:
    nanoseconds: 44810127842
  files:
  - duration:
      nanoseconds: 44810127842
    message_count: 4506
    path: arm_test.mcap
    starting_time:
      nanoseconds_since_epoch: 1735689600001176168
  message_count: 4506
  relative_file_paths:
  - arm_test.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1735689600001176168
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 4482
    topic_metadata:
      name: /joint_states
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 24
    topic_metadata:
      name: /movement_markers
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  version: 9
