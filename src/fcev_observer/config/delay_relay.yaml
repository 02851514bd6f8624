# Delay relay (fcev_observer delay_relay): the emulated Internet on one host.
# Units in the names (_s = seconds); see `ros2 run fcev_observer delay_relay --help`.
delay_relay:
  ros__parameters:
    lockstep: false               # true with the lock-step clock (fcev run)
    step_period_s: 0.01           # [s] step of the graph
    coupling_reliability: reliable  # reliable | best_effort (QoS of the coupling topics)
    statistics_period_s: 1.0      # [s] /link/statistics and /diagnostics
    site1_to_site2:
      enabled: true
      model: constant             # constant | jitter | trace
      delay_s: 0.25               # [s] one-way base delay t_d1
      # jitter: {distribution: normal, std_s: 0.01}          # model jitter
      # trace: {file: ping.txt, format: ping}                # model trace (one_way | rtt | ping)
      loss:
        model: none               # none | bernoulli (rate) | gilbert_elliott
      reorder: false              # order kept unless true
      seed: 2
    site2_to_site1:
      enabled: true
      model: constant
      delay_s: 0.25               # [s] one-way base delay t_d2
      loss:
        model: none
      reorder: false
      seed: 3
