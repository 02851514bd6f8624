# Two benches in the loop: the headline link (400 ms one way, the study's sliding
# observer, lambda 0.5 1/s) on 40 s of WLTC class 3b (589-629 s, the car at rest at the
# start), with site 1's fuel cell system and site 2's in-wheel motors as rigs whose
# hardware differs from the models the sites run: a stack with 10 % more ohmic resistance
# (22 cells then reach at most 6.36 kW, so its peak power is 6.3 kW) and motors 5 %
# less efficient at their rated point (0.874 against 0.92). `fcev run` starts one
# `fcev_rig` process per rig; the offline engine runs the same rig physics (noise off),
# so the two engines agree (docs/rigs.md). The ideal-link reference and the uncompensated
# run (for p_n) run with the same benches.
name: rigs
description: Fuel cell (+10 % resistance) and motors (-5 % efficiency) as rigs, 400 ms, sliding 0.5.
cycle: {name: wltc_class3b, start_s: 589.0, end_s: 629.0}
step_s: 0.01
recording_period_s: 0.1
diagnostics_period_s: 1.0
link:
  model: constant
  delay_s: 0.4
compensation:
  - {compensator: none}
  - {compensator: sliding, lambda: 0.5}
rigs:
  fuel_cell:
    actuator: {lag_s: 0.1, rate_limit_w_per_s: 5000.0}
    fuel_cell: {ohmic_resistance_ohm: 0.00033, peak_power_w: 6300.0}
  motor:
    actuator: {lag_s: 0.02, rate_limit_nm_per_s: 5000.0}
    motor: {rated_efficiency: 0.874}
seeds: [1]
