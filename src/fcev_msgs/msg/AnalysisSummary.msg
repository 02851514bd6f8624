# Summary of an analysed results directory, published by the analysis node.

# stamp: time the analysis finished on the node's ROS clock.
std_msgs/Header header

# Results directory that was analysed.
string directory

# Path of the HTML report that was written.
string report

# Fidelity indicators and energy figures, one row each.
IndicatorRow[] indicators
EnergyRow[] energy
