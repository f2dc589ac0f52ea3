# room_sim: the room world as a node (ros2 run ppsr_ros room_sim --ros-args --params-file room_sim.yaml).
# Every parameter is read once at start (read-only); ros2 param describe shows its range.
/**:
  ros__parameters:
    layout: paper          # room layout: paper | swapped
    seed: 0                # seed of the start states and the sensor noise (>= 0)
    noise: 0.0             # sensor noise standard deviation, uint8 units (>= 0)
    start_policy: random   # how an empty reset starts an episode: random | fixed
    start_state: [0.0]     # the start state of start_policy fixed: [x, y, theta]
    frame_id: room_sim     # frame_id of the published headers
