# Monte-Carlo sweep: seeds x jitter x loss x model-copy mismatch draws, metrics only.
# A 200 s segment of WLTC class 3b (the medium phase from 589 s), 250 and 500 ms base
# delay, normal or shifted-gamma jitter, 1 % Bernoulli or 2 % Gilbert-Elliott loss, four
# seeds; no compensation, the study's observer (lambda 0.5), exact model copies and five
# draws of +-10 % mismatch of the copies: vehicle mass, drag coefficient, frontal area,
# battery cell resistance. (A motor efficiency 10 % up exceeds 1, and a fuel cell
# resistance 10 % up fails the stack's check that it reaches its peak power.)
# 256 rows and the ideal-link reference run; bags off: the manifest keeps each run's
# summary. bench/sweep.py runs it through Dask.
name: sweep
description: Monte-Carlo sweep of link and model-copy mismatch, metrics only (200 s WLTC).
cycle: {name: wltc_class3b, start_s: 589.0, end_s: 789.0}
step_s: 0.01
recording_period_s: 0.1
diagnostics_period_s: 1.0
bags: false
link:
  model: jitter
  delay_s: [0.25, 0.5]
  jitter:
    - {distribution: normal, std_s: 0.01}
    - {distribution: shifted_gamma, shape: 2.0, scale_s: 0.01}
  loss:
    - {model: bernoulli, rate: 0.01}
    - {model: gilbert_elliott, p_good_to_bad: 0.01, p_bad_to_good: 0.49}
compensation:
  - {compensator: none}
  - {compensator: sliding, lambda: 0.5}
  - {compensator: model_based}
  - compensator: model_based
    mismatch:
      draws: 5
      spread: 0.1
      seed: 13
      site2: [vehicle.mass_kg, vehicle.drag_coefficient, vehicle.frontal_area_m2]
      site1: [battery.cell_resistance_ohm]
seeds: {first: 1, count: 4}
