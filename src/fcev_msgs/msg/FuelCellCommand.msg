# Command from site 1 to its fuel cell system when that is a rig (a test stand or the
# fcev_rig emulator), published every step on /site1/fuel_cell/command. The rig answers
# with its measurement on /site1/fuel_cell/state (fcev_msgs/FuelCellState).

# stamp: the site's step time t_k on its ROS clock.
std_msgs/Header header

# Step index k of the site: 0 for the first command, +1 every step.
uint64 seq

# Stack output power the fuel cell system is to deliver to the DC bus [W], >= 0: the
# energy management's rate-limited set-point (idle power in the site's safe state).
float64 power_setpoint

# Power commanded by the energy management before its rate limit [W], >= 0
# (informational; the rig copies it into FuelCellState.power_command).
float64 power_command
