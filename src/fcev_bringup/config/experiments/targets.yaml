# Issue 13, item 5 ("Compensation that holds"): the targets at 500 ms one way and at
# 300/500 ms asymmetric, full WLTC class 3b; the mechanism and the numbers are in
# docs/compensation.md.
#
# - exact model copies, p_n <= 0.10 on all four signals, on a constant link (the extra
#   rows) and on the jittery, lossy one (the matrix);
# - +-10 % mismatch of the copies (vehicle mass, drag area through the drag coefficient,
#   motor efficiency, fuel cell and battery resistance), shifted-gamma jitter and 2 %
#   Gilbert-Elliott loss: p_n <= 0.30 on all four signals and H2, fuel cell and battery
#   energy within 1 % of the ideal-link reference. Both corners of the box (every factor
#   1.1, every factor 0.9) and four draws inside it;
# - the study's observer (lambda 0.5) and the model_based copies beside them, flagged by
#   the report's run checks if they oscillate.
#
# The sites differ from the default preset in two values, so that a copy 10 % above them
# is a valid model: the stack has 24 cells (22, the default, is the smallest stack that
# reaches the 6.5 kW peak, so a copy with 10 % more cell resistance fails that check), and
# the motors' rated efficiency is 0.88 (0.92 * 1.1 > 1).
name: targets
description: Compensation targets of issue 13 item 5 at 500 and 300/500 ms (WLTC class 3b).
cycle: {name: wltc_class3b}
step_s: 0.01
recording_period_s: 0.1
site1: {overrides: {fuel_cell.n_cells: 24}}
site2: {overrides: {motor.rated_efficiency: 0.88}}
link:
  model: jitter
  site1_to_site2: {delay_s: [0.5, 0.3]}
  site2_to_site1: {delay_s: 0.5}
  jitter: {distribution: shifted_gamma, shape: 2.0, scale_s: 0.01}
  loss: {model: gilbert_elliott, p_good_to_bad: 0.01, p_bad_to_good: 0.49}
compensation:
  - {compensator: none}
  - {compensator: sliding, lambda: 0.5}
  - {compensator: model_based}
  - {compensator: model_aligned}
  - compensator: model_based
    model_copy: &corners
      - site2: {scale: {vehicle.mass_kg: 1.1, vehicle.drag_coefficient: 1.1,
                        motor.rated_efficiency: 1.1}}
        site1: {scale: {fuel_cell.ohmic_resistance_ohm: 1.1,
                        fuel_cell.activation_resistance_ohm: 1.1,
                        battery.cell_resistance_ohm: 1.1}}
      - site2: {scale: {vehicle.mass_kg: 0.9, vehicle.drag_coefficient: 0.9,
                        motor.rated_efficiency: 0.9}}
        site1: {scale: {fuel_cell.ohmic_resistance_ohm: 0.9,
                        fuel_cell.activation_resistance_ohm: 0.9,
                        battery.cell_resistance_ohm: 0.9}}
  - {compensator: model_aligned, model_copy: *corners}
  - compensator: model_aligned
    mismatch:
      draws: 4
      spread: 0.1
      seed: 5
      site2: [vehicle.mass_kg, vehicle.drag_coefficient, motor.rated_efficiency]
      site1: [fuel_cell.ohmic_resistance_ohm, fuel_cell.activation_resistance_ohm,
              battery.cell_resistance_ohm]
extra:  # the constant link: exact copies against no compensation
  - &constant
    compensator: none
    site1_to_site2: {model: constant, delay_s: 0.5, loss: {model: none}}
    site2_to_site1: {model: constant, delay_s: 0.5, loss: {model: none}}
  - {<<: *constant, compensator: model_based}
  - {<<: *constant, compensator: model_aligned}
  - &constant_asymmetric
    compensator: none
    site1_to_site2: {model: constant, delay_s: 0.3, loss: {model: none}}
    site2_to_site1: {model: constant, delay_s: 0.5, loss: {model: none}}
  - {<<: *constant_asymmetric, compensator: model_based}
  - {<<: *constant_asymmetric, compensator: model_aligned}
seeds: [1]
