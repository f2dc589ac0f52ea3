# explorer: uniform random actions in fixed-length episodes (ros2 run ppsr_ros explorer --ros-args --params-file explorer.yaml).
/**:
  ros__parameters:
    episodes: 10             # episodes to run, then exit (>= 1)
    steps: 20                # actions per episode (>= 1)
    seed: 0                  # seed of the random actions (>= 0)
    rate: 0.0                # actions per second at most; 0: as fast as the simulator answers (>= 0)
    n_actions: 6             # actions to draw from (1..255)
    resend_timeout: 1.0      # seconds before an unanswered action or reset is sent again (> 0)
    wait_for_subscribers: 0  # start once ground_truth has this many other subscribers (>= 0)
    observation_topic: ''    # also wait for a subscriber of this topic ('': none)
    progress: false          # print "progress k/N" on stdout after each episode
