rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    written_by: promp_predictor_ros.bagtools
  duration:
    nanoseconds: 95220759673
  files:
  - duration:
      nanoseconds: 95220759673
    message_count: 4810
    path: point_demos.mcap
    starting_time:
      nanoseconds_since_epoch: 1735689600000561257
  message_count: 4810
  relative_file_paths:
  - point_demos.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1735689600000561257
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 4762
    topic_metadata:
      name: /tool_tip
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: 
        RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  - message_count: 48
    topic_metadata:
      name: /movement_markers
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  version: 9
