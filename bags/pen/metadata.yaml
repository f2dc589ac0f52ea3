rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 6330395417
  starting_time:
    nanoseconds_since_epoch: 1797180252302666117
  message_count: 12400
  topics_with_message_count:
  - topic_metadata:
      name: /pen/action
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
    message_count: 4000
  - topic_metadata:
      name: /pen/ground_truth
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
    message_count: 4200
  - topic_metadata:
      name: /pen/tactile/pressures
      type: ppsr_msgs/msg/TactilePressures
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
      type_description_hash: RIHS01_7686defb878c1e5ba4c16e250ffa725d62a9d57aafa4ea16b0b54bebc2324fa2
    message_count: 4200
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - pen_0.mcap
  files:
  - path: pen_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797180252302666117
    duration:
      nanoseconds: 6330395417
    message_count: 12400
  custom_data:
    writer: ppsr_ros
    world: pen
    layout: ''
    seed: '3'
    episodes: '200'
    steps: '20'
  ros_distro: jazzy
