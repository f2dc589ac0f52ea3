# recorder: the configured topics into a rosbag2/MCAP bag (ros2 run ppsr_ros recorder --ros-args --params-file recorder.yaml -p output:=BAG).
# custom_data (key=value strings kept in every file) has no default: give it with -p custom_data:="['world=room']".
/**:
  ros__parameters:
    output: ''               # the bag directory to create (required; must not exist)
    topics: [action, ground_truth, camera/image_raw, tactile/pressures, belief, pose, pose_estimate, markers]  # relative names resolve in the namespace
    max_file_bytes: 0        # start a new .mcap file past this many bytes; 0: never (>= 0)
    max_file_seconds: 0.0    # start a new .mcap file past this many seconds of data; 0: never (>= 0)
    flush_period: 0.5        # seconds between flushes of the chunk in progress (0.001..1; a SIGKILL loses at most this)
    compression: zstd        # MCAP chunk compression: zstd | lz4 | none
    chunk_bytes: 1048576     # MCAP chunk size before compression, bytes (>= 1)
    file_stem: ''            # .mcap files are named <file_stem>_<i>.mcap ('': the bag directory's name)
    autostart: true          # configure and activate at start; false: wait for the lifecycle services (managed node)
