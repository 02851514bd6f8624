# Energy figures of one run of the analysis.

# Run identifier as in manifest.json.
string run_id

# Hydrogen consumed [g].
float64 hydrogen

# Fuel cell output energy [kJ].
float64 fuel_cell_energy

# Battery output energy [kJ], + discharged.
float64 battery_energy

# Total source energy (fuel cell + battery) [kJ].
float64 source_energy

# State of charge at the end of the run [-], in [0, 1].
float64 final_soc

# Distance driven [m].
float64 distance
