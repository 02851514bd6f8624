# Longitudinal vehicle state at site 2, published every step on /site2/vehicle/state.

# stamp: sample time on the site's ROS clock.
std_msgs/Header header

# Vehicle speed [m/s], >= 0.
float64 speed

# Longitudinal acceleration [m/s^2].
float64 acceleration

# Distance driven since the start of the run [m].
float64 distance

# Force of the friction brakes at the wheels [N], >= 0.
float64 brake_force
