rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    written_by: promp_predictor_ros.bagtools
  duration:
    nanoseconds: 13160667964
  files:
  - duration:
      nanoseconds: 13160667964
    message_count: 665
    path: point_repeat.mcap
    starting_time:
      nanoseconds_since_epoch: 1735689600000545775
  message_count: 665
  relative_file_paths:
  - point_repeat.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1735689600000545775
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 659
    topic_metadata:
      name: /tool_tip
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: 
        RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  - message_count: 6
    topic_metadata:
      name: /movement_markers
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  version: 9
