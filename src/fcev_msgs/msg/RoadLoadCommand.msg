# Command from site 2 to its chassis dynamometer when the road load is a rig (a roller
# bench that emulates the road load and the car's inertia, or the fcev_rig emulator),
# published every step on /site2/road_load/command. The rig answers with the vehicle
# speed it measures on /site2/road_load/measurement (geometry_msgs/TwistStamped:
# twist.linear.x [m/s], + forward).

# stamp: the site's step time t_k on its ROS clock.
std_msgs/Header header

# Step index k of the site: 0 for the first command, +1 every step.
uint64 seq

# Torque at the driven wheels, all of them together [N*m]: + driving forward, - braking.
# What the motors deliver after the transmission (+ motoring, - regenerating) minus what
# the friction brakes take, times the site's tyre radius: the bench turns it into the
# force at its rollers with its own tyre radius. It does not drive the car backwards.
float64 wheel_torque
