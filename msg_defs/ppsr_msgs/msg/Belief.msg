# The runtime's filtered belief state after an observation, and the action it chose from it.

std_msgs/Header header
uint32 episode
uint32 step
# Belief state b_t (length = model dimension d).
float64[] state
# The action index published for this belief.
uint8 action
# The policy's value estimate at this belief.
float64 value
# Identifier of the model that produced the belief (hash of the model file).
string model_id
