# belief_runtime: the learned agent (ros2 run ppsr_ros belief_runtime --ros-args --params-file belief_runtime.yaml -p model:=M.npz).
# start_states (a flat list, one start state per episode, cycled) has no default: unset, each reset uses the
# simulator's start policy; give it with -p start_states:="[22.5, 30.0, 1.0]".
/**:
  ros__parameters:
    model: ''                  # the model file (.npz) to load (required)
    episodes: 0                # episodes to run, then exit; 0: until stopped (>= 0)
    max_steps: 100             # actions per episode at most (>= 1)
    stop_at_goal: true         # end an episode when the goal is in view (room)
    reset_timeout: 5.0         # seconds to wait for a reset and its first observation before resetting again (> 0)
    wait_for_subscribers: 0    # start once action has this many subscribers (>= 0)
    observation_timeout: 1.0   # seconds to wait for the observation of an action before asking again (> 0)
    observation_retries: 3     # times an action is sent again before the episode ends as failed (>= 0)
    seed: 0                    # exploration draws of a model that explores: episode i, step t as start i of an evaluation with this seed (>= 0)
    lookup_threads: 1          # threads the policy look-up's actions are searched on; 0: all cores (>= 0; the same actions whatever the count)
    autostart: true            # configure and activate at start; false: wait for the lifecycle services (managed node)
