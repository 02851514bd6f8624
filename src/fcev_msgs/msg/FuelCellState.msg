# State of the PEM fuel cell system at site 1, published every step on
# /site1/fuel_cell/state.

# stamp: sample time on the site's ROS clock.
std_msgs/Header header

# Stack terminal voltage [V].
float64 stack_voltage

# Stack current [A], >= 0.
float64 current

# Electrical output power of the stack [W], >= 0.
float64 power

# Power commanded by the energy management before the rate limit [W].
float64 power_command

# Hydrogen mass flow consumed (Faraday's law plus purge losses) [kg/s].
float64 h2_mass_flow

# Hydrogen consumed since the start of the run [kg], cumulative.
float64 h2_consumed

# Stack efficiency U*I / (m_dot_H2 * LHV) [-]; 0 while no current flows.
float64 efficiency
