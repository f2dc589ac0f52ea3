# Fingertip pressure readings of the pen world.

std_msgs/Header header
uint32 episode
uint32 step
# Row-major readings: fingers x taxels_per_finger values.
float32[] pressures
uint32 fingers
uint32 taxels_per_finger
