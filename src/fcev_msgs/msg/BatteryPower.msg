# Output power of the battery pack at site 1, published every step on
# /site1/battery/power beside sensor_msgs/BatteryState on /site1/battery/state.

# stamp: sample time on the site's ROS clock.
std_msgs/Header header

# Pack output power [W]: + discharging (into the DC bus), - charging.
float64 power

# Pack current [A]: + discharging, - charging
# (sensor_msgs/BatteryState uses the opposite sign for its current field).
float64 current

# Mean cell temperature [K].
float64 temperature
