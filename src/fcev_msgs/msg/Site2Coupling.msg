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

# Operating state of the sending site when it made this sample (docs/design.md,
# "Coupling status"). A receiving site enters its own safe state while the newest sample
# says STATUS_ESTOP. On .../estimate: the status of the newest sample the observer received.
# Normal operation: the values follow the site's models.
uint8 STATUS_RUNNING=0
# Safe state for a reason of the site's own (link down, the other site's e-stop, node
# deactivated): the values are those of the safe state.
uint8 STATUS_SAFE_STATE=1
# This site's e-stop is latched: safe state until it is reset at this site.
uint8 STATUS_ESTOP=2
uint8 status
