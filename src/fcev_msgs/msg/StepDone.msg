# Sent by every stepping node when it has finished a step, so that the lock-step
# clock can advance simulated time (non-real-time mode of co-simulation), and so
# that every subscriber knows how many messages the step produced on each topic.

# stamp: simulated time of the step that was finished.
std_msgs/Header header

# Fully qualified name of the node that finished the step.
string node

# Index of the finished step (0 for the step at t = 0). READY marks a node that has
# created its publishers and subscriptions and waits for the first step.
uint64 step
uint64 READY = 18446744073709551615

# Output topics of the node and the number of messages it has published on each
# since it started, counted at the end of this step (same order as topics).
string[] topics
uint64[] counts
