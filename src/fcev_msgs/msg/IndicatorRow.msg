# One fidelity indicator of the analysis (docs/models.md, Analysis indicators).

# Run identifier as in manifest.json.
string run_id

# Signal: "vehicle_speed", "fuel_cell_power", "battery_power", "motor_torque".
string signal

# p = ||v - v_i||_2 on the common time grid [unit of the signal].
float64 p

# p_n = ||v - v_i||_2 / ||v_d - v_i||_2 [-]; NaN where the run has no delayed reference.
float64 p_n
