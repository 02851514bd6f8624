# Command from site 2 to its in-wheel e-motors when they are a rig (motors on a
# dynamometer, or the fcev_rig emulator), published every step on /site2/motor/command.
# The rig answers with its measurement on /site2/motor/measurement
# (fcev_msgs/MotorMeasurement).

# stamp: the site's step time t_k on its ROS clock.
std_msgs/Header header

# Step index k of the site: 0 for the first command, +1 every step.
uint64 seq

# Shaft torque set-point of each motor [N*m], one entry per motor: + motoring (drawing
# from the DC bus), - generating (regenerative braking). The site's torque split, within
# its motor envelope and regeneration limit; the friction brakes are not part of it.
float64[] torque_setpoint

# Shaft speed the dynamometer is to hold [rad/s], >= 0: the speed of the site's vehicle
# model at t_k (the dynamometer emulates the road and the vehicle's inertia).
float64 speed_setpoint
