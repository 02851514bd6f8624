# The headline configuration: 400 ms one-way delay in both directions with the study's
# sliding observer (lambda 0.5 1/s), with its references: no delay, and 400 ms without
# compensation. A 200 s segment of WLTC class 3b (the medium phase from 589 s, the car
# at rest at its start), short enough to run through the live ROS graph in minutes
# (`fcev run`); the same file runs offline (`fcev experiment`) for the comparison.
name: headline
description: 400 ms, sliding observer lambda 0.5, with 0 ms and uncompensated references.
cycle: {name: wltc_class3b, start_s: 589.0, end_s: 789.0}
step_s: 0.01
recording_period_s: 0.1
diagnostics_period_s: 1.0
site1: {preset: default}
site2: {preset: default}
link:
  model: constant
  delay_s: 0.4
compensation:
  - {compensator: none}
  - {compensator: sliding, lambda: 0.5}
extra:
  - {delay_s: 0.0, compensator: none}
seeds: [1]
