# Recorder (fcev_bringup recorder): rosbag2 MCAP bag of the coupling and state topics.
recorder:
  ros__parameters:
    bag_path: fcev_bag            # directory to create
    # relative to the recorder's namespace; the bag gets them without it
    topics: [site1/coupling/out, site1/coupling/in, site1/coupling/estimate,
             site2/coupling/out, site2/coupling/in, site2/coupling/estimate,
             site1/fuel_cell/state, site1/battery/state, site1/battery/power,
             site1/driver/state, site2/motor/state, site2/vehicle/state,
             site1/observer/status, site2/observer/status, link/statistics, diagnostics,
             parameter_changes]
    flush_period_s: 1.0           # [s] wall time between flushes (SIGKILL loses at most this)
    lockstep: false
    step_period_s: 0.01
    stepping_nodes: [site1, site2, delay_relay, observer_site1, observer_site2]
