# metadata.yaml as `ros2 bag record -s mcap /building/measurement /diagnostics` of ROS 2
# Jazzy writes it for this graph, written by hand from rosbag2's source (branch jazzy,
# 64717ee8): rosbag2_storage/include/rosbag2_storage/yaml.hpp (fields and their order per
# version, BagMetadata::version = 9), rosbag2_storage/src/rosbag2_storage/qos.cpp (version
# 9: QoS policies as rmw's strings, durations as {sec, nsec}), rosbag2_cpp
# sequential_writer.cpp (ros_distro = $ROS_DISTRO), and rosbag2_tests/resources/mcap/
# bag_with_topics_and_service_events/metadata.yaml (a real file of version 8: ~ for an
# empty custom_data, "" for no compression, RMW_DURATION_INFINITE as 9223372036 s
# 854775807 ns). history 'unknown' and depth 0 are what DDS discovery reports for a remote
# publisher (rclpy get_publishers_info_by_topic here: history 3 = UNKNOWN, depth 0), which
# is what rosbag2 records.
rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 1499000000
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 1508
  topics_with_message_count:
    - topic_metadata:
        name: /building/measurement
        type: sensor_msgs/msg/JointState
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
      message_count: 1500
    - topic_metadata:
        name: /diagnostics
        type: diagnostic_msgs/msg/DiagnosticArray
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: volatile
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
      message_count: 8
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - rosbag2_2025_01_01-00_00_00_0.mcap
  files:
    - path: rosbag2_2025_01_01-00_00_00_0.mcap
      starting_time:
        nanoseconds_since_epoch: 0
      duration:
        nanoseconds: 1499000000
      message_count: 1508
  custom_data: ~
  ros_distro: jazzy
