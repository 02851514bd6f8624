# Command from site 1 to its battery pack when that is a rig (a battery cycler, or the
# fcev_rig emulator), published every step on /site1/battery/command. The rig answers
# with its measurement on /site1/battery/state (sensor_msgs/BatteryState: voltage,
# current < 0 discharging, percentage = SOC, temperature).
#
# A power set-point, not a current: site 1's bus balance decides the power the battery
# must supply (the power request minus what the fuel cell delivers); the current that
# gives that power depends on the pack's own open-circuit voltage and resistance, which
# only the bench knows, so the cycler runs in constant-power mode and its power loop
# finds the current.

# stamp: the site's step time t_k on its ROS clock.
std_msgs/Header header

# Step index k of the site: 0 for the first command, +1 every step.
uint64 seq

# Terminal power the pack is to deliver to the DC bus [W]: + discharging (into the bus),
# - charging (taken from the bus, e.g. regenerative braking or fuel cell surplus). The
# pack's current and SOC limits apply at the bench.
float64 power_setpoint
