# State of the four in-wheel e-motors at site 2, published every step on /site2/motor/state.

# stamp: sample time on the site's ROS clock.
std_msgs/Header header

# Total motor output torque at the motor shafts [N*m]; + driving, - generating.
float64 torque

# Motor shaft speed [rad/s], >= 0.
float64 speed

# Electrical power [W]: + drawn from the DC bus, - fed back (regeneration).
float64 electrical_power

# Efficiency of the operating point [-], in (0, 1].
float64 efficiency

# Source power the site-2 model received or estimated (p_ist) [W].
float64 supply_power

# Cumulative bus energy mismatch between site 2's demand and the supply it was
# told about, integral of (electrical_power - supply_power) dt [J].
float64 bus_energy_error
