# Measurement of the in-wheel e-motors as a rig (a dynamometer's torque flanges and the
# inverters' power analyser, or the fcev_rig emulator), published on
# /site2/motor/measurement at the rig's rate. Site 2 uses it in place of its motor model.

# stamp: the time the bench sampled the values (the same clock as the site).
std_msgs/Header header

# Shaft torque of each motor [N*m], one entry per motor: + motoring, - generating.
float64[] torque

# Shaft speed of each motor [rad/s], one entry per motor, >= 0.
float64[] speed

# Electrical power of all motors together at the DC bus [W]: + drawn from the bus,
# - fed back (regeneration).
float64 electrical_power
