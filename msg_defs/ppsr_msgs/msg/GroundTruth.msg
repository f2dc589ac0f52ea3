# The simulator's true state after a step: the label for the P-PSR priors and for evaluation.
# Never used by the runtime node.

std_msgs/Header header
uint32 episode
uint32 step
# Room: x, y (units), theta (rad). Pen: angle (rad).
float64[] state
# True when the step's motion was stopped by a wall (room) or the table (pen).
bool collided
