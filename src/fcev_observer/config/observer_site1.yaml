# Observer at site1 (fcev_observer observer): reconstructs the vehicle speed and power request (from site 2)
# from the delayed samples on /site1/coupling/in and publishes /site1/coupling/estimate.
observer_site1:
  ros__parameters:
    site: site1
    lockstep: false
    step_period_s: 0.01           # [s]
    coupling_reliability: reliable
    status_period_s: 1.0          # [s] /site1/observer/status and /diagnostics
    compensator:
      type: sliding               # none | sliding | extrapolation | model_based
      lambda: 0.5                 # [1/s] sliding-observer gain; stable for lambda*t_d < pi/2
      adaptive: false             # true: lambda = lambda_delay_product / measured delay
      lambda_delay_product: 0.36787944117144233   # [-] 1/e: fastest decay without oscillation
      order: 1                    # extrapolation polynomial order
      window: 0                   # extrapolation samples fitted (0 = order + 1)
      filter_s: 0.0               # [s] model_based residual low-pass (0 = hold)
      delay_filter_s: 1.0         # [s] smoothing of the measured delay
      history_s: 5.0              # [s] must exceed the delay
      allow_unstable: false       # research only
      delay_s: 0.25               # [s] expected one-way delay for the stability check (< 0: none)
    model:                        # model_based only: the remote site's model copy
      params_file: ''             # remote site's parameter file ('' = preset below)
      preset: default
