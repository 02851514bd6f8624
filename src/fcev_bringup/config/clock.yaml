# Simulated time on one host (fcev_bringup clock).
clock:
  ros__parameters:
    mode: lockstep                # lockstep | paced
    step_period_s: 0.01           # [s]
    end_time_s: 1799.99           # [s] last step of WLTC class 3b (0 = until shut down)
    real_time_factor: 1.0         # paced: simulated s per wall s
    # node names relative to the clock's namespace
    stepping_nodes: [site1, site2, delay_relay, observer_site1, observer_site2, recorder]
    lagging_nodes: [recorder]     # may lag one step: keeps the recorder off the critical path
    start_delay_s: 0.5            # [s] wall time after every node is ready
    progress_period_s: 1.0        # [s]
