# pen_sim: the grasped pen as a node (ros2 run ppsr_ros pen_sim --ros-args --params-file pen_sim.yaml).
# Every parameter is read once at start (read-only); ros2 param describe shows its range.
/**:
  ros__parameters:
    seed: 0                # seed of the start states and the sensor noise (>= 0)
    noise: 0.02            # sensor noise standard deviation, pressure units (>= 0)
    start_policy: random   # how an empty reset starts an episode: random | fixed
    start_state: [0.0]     # the start state of start_policy fixed: [angle] (rad)
    frame_id: pen_sim      # frame_id of the published headers
