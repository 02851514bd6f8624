# Driver (speed controller) state at site 1, published every step on /site1/driver/state.

# stamp: sample time on the site's ROS clock.
std_msgs/Header header

# Drive-cycle reference speed at the stamp [m/s].
float64 reference_speed

# Torque demand T_soll sent to site 2 [N*m]; + propulsion, - braking.
float64 torque_demand

# Speed the controller acted on (received or estimated vehicle speed) [m/s].
float64 feedback_speed
