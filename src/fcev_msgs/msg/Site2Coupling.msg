# Coupling sample sent by site 2 (e-motors, vehicle) to site 1.
# Published on /site2/coupling/out, relayed to /site1/coupling/in; the observer's
# reconstruction of the same signals is published on /site1/coupling/estimate.

# stamp: sample time on the sender's ROS clock (kept unchanged by relays);
# on .../estimate: the time the estimate is for.
std_msgs/Header header

# Sequence number: 0 for the first sample, +1 for every sample the sender publishes.
uint64 seq

# Longitudinal vehicle speed v_act [m/s], >= 0.
float64 vehicle_speed

# Electrical power the motors request from the DC bus, p_req [W].
# + drawn from the bus (driving), - fed back into the bus (regeneration).
float64 power_request
