# The study's matrix: one-way delay {0, 250, 400, 500} ms in both directions
# x compensation {none, sliding observer with lambda 0.5, 1, 1.5 1/s}, on WLTC class 3b.
# 16 runs. lambda*t_d <= 1.5*0.5 = 0.75 < pi/2: every observer is stable.
# Further compensators are extra rows in compensators.yaml (not replacements).
name: paper
description: Delay x sliding-observer gain matrix of the study (WLTC class 3b).
cycle: {name: wltc_class3b}
step_s: 0.01
recording_period_s: 0.1
diagnostics_period_s: 1.0
site1: {preset: default}
site2: {preset: default}
link:
  model: constant
  delay_s: [0.0, 0.25, 0.4, 0.5]
compensation:
  - {compensator: none}
  - {compensator: sliding, lambda: [0.5, 1.0, 1.5]}
seeds: [1]
