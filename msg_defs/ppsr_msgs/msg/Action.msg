# One action of the agent (explorer or runtime) for the step it advances.
# The simulator applies it only when episode is the current one and step = last step + 1;
# it publishes the observation and ground truth for that step stamped with header.stamp.

std_msgs/Header header
uint32 episode
uint32 step
# Room: index = 3 * forward + turn, forward in {0, 1} units, turn in {0: -15 deg, 1: 0 deg, 2: +15 deg}.
# Pen: the six pushes, in the order documented by sim_nodes.pen.
uint8 index
