rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 10883973131
  starting_time:
    nanoseconds_since_epoch: 1797180226939072394
  message_count: 15500
  topics_with_message_count:
  - topic_metadata:
      name: /room/action
      type: ppsr_msgs/msg/Action
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: automatic
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_b6bd06b0b9b2f1afae8a0e14670fea2c784882064c0c3bb65705782a15a6ded6
    message_count: 5000
  - topic_metadata:
      name: /room/ground_truth
      type: ppsr_msgs/msg/GroundTruth
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: automatic
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_40afffb7b7995cc580d2ea30ce6b66cbce4169cfea763dd984454ac2d42aafff
    message_count: 5250
  - topic_metadata:
      name: /room/camera/image_raw
      type: sensor_msgs/msg/Image
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 0
        reliability: best_effort
        durability: volatile
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: automatic
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47
    message_count: 5250
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - room_paper_0.mcap
  files:
  - path: room_paper_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797180226939072394
    duration:
      nanoseconds: 10883973131
    message_count: 15500
  custom_data:
    writer: ppsr_ros
    world: room
    layout: paper
    seed: '1'
    episodes: '250'
    steps: '20'
  ros_distro: jazzy
