# Sent by every stepping node when it has finished a step, so that the lock-step
# clock can advance simulated time (non-real-time mode of co-simulation).

# stamp: simulated time of the step that was finished.
std_msgs/Header header

# Fully qualified name of the node that finished the step.
string node

# Index of the finished step (0 for the step at t = 0).
uint64 step
