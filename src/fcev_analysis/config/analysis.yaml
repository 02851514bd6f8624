# Analysis node parameters (ROS 2 parameter file, node analysis); units in brackets.
analysis:
  ros__parameters:
    directory: ''  # [path] results directory to analyse at start; '' waits for /analysis/analyze calls
    window_s: [600.0, 800.0]  # [s] time window [start, stop] of the time-series figures; floats, 0 <= start < stop
    study_lambda: 0.5  # [1/s] gain of the observer runs in the study transparency group set (the study's); a number in [0, 1000]
    groups: ['']  # [-] extra transparency group set: run ids or DELAY_MS/COMPENSATOR[/LAMBDA], at least two; [''] for none
    shutdown_after_analysis: false  # [-] exit after the analysis of directory (code 0 on success, 2 on an analysis error)
