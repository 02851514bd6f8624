# Status of the delay compensator of one received signal of a site; published
# periodically, one message per received signal.

# stamp: time of the status on the publisher's ROS clock.
std_msgs/Header header

# Received signal the status is for, a coupling field of the other site's message:
# "vehicle_speed" or "power_request" at site 1, "torque_demand" or "source_power" at site 2.
string signal

# Compensator in use: "none", "sliding", "extrapolation", "model_based".
string compensator

# Observer gain lambda [1/s] (0 when the compensator has none).
float64 gain

# Delay the compensator works with, measured from message stamps [s].
float64 delay

# Product gain * delay [-]; the sliding observer is stable for 0 < gain*delay < pi/2.
float64 gain_delay_product

# True while gain*delay is inside the stable range (always true without a gain).
bool stable

# Samples used, sequence gaps, late samples and invalid (NaN/inf) samples dropped.
uint64 samples
uint64 gaps
uint64 late
uint64 invalid
