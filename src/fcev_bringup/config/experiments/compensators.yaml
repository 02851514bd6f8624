# Compensators beyond the study, compared at 400 ms one-way delay in both directions
# with the same metrics: the references (0 ms and 400 ms without compensation), the
# study's observer (lambda 1), the delay-adaptive observer (lambda*t_d = 1/e),
# linear extrapolation (least squares over 0.5 s: over two 10 ms samples it amplifies
# the steps of torque and power 40-fold) and the model-based observer (local model copies).
name: compensators
description: Compensators at 400 ms one-way delay (WLTC class 3b).
cycle: {name: wltc_class3b}
step_s: 0.01
recording_period_s: 0.1
link:
  model: constant
  delay_s: 0.4
compensation:
  - {compensator: none}
  - {compensator: sliding, lambda: 1.0}
  - {compensator: sliding, adaptive_product: 0.36787944117144233}
  - {compensator: extrapolation, window: 50}   # least-squares line over the last 0.5 s
  - {compensator: model_based}
extra:
  - {delay_s: 0.0, compensator: none}
seeds: [1]
