# Coupling sample sent by site 1 (fuel cell, battery, ECU, driver) to site 2.
# Published on /site1/coupling/out, relayed to /site2/coupling/in; the observer's
# reconstruction of the same signals is published on /site2/coupling/estimate.

# stamp: sample time on the sender's ROS clock (kept unchanged by relays);
# on .../estimate: the time the estimate is for.
std_msgs/Header header

# Sequence number: 0 for the first sample, +1 for every sample the sender publishes.
uint64 seq

# Total torque demand for the four in-wheel motors T_soll [N*m].
# + propulsion, - braking (regeneration and friction brakes share it at site 2).
float64 torque_demand

# Power the sources (fuel cell + battery) deliver to the DC bus, p_ist [W].
# + into the bus (discharging), - out of the bus (charging by regeneration).
float64 source_power
