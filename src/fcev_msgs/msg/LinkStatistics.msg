# Statistics of one direction of the coupling link, as seen by the relay or the
# receiving site; published periodically.

# stamp: time of the statistics on the publisher's ROS clock.
std_msgs/Header header

# Direction: "site1_to_site2" or "site2_to_site1".
string direction

# Samples received from the sender.
uint64 received

# Samples delivered to the receiver.
uint64 delivered

# Samples dropped by the emulated loss model.
uint64 lost

# Samples dropped by the receiver's checks (fcev_common.coupling.CouplingReceiver): a
# field non-finite or out of range, a stamp ahead of the receiver's clock, a seq jump.
uint64 invalid

# Sequence numbers missing at the receiver (gaps), counted once each.
uint64 gaps

# Samples older than one already delivered (late or reordered).
uint64 late

# Measured one-way delay, arrival time - header.stamp [s]: last, mean, min, max, 99th percentile.
float64 delay_last
float64 delay_mean
float64 delay_min
float64 delay_max
float64 delay_p99
