# Parameters of the five nodes for the experiment (ros2 launch / --params-file).
# Every parameter has a declared range; a value outside it is refused at start-up.
# Keys are /**/<node>, so the file applies under any namespace (launch argument namespace:=).
/**/trajectory_publisher:
  ros__parameters:
    profile: short          # short | paper | paper_sim
    rate_hz: 1024.0
    step: false             # true: the paper's step reference in the point-to-point phases
    circle_law: trapezoid
    frame_id: base_link
    autostart: true         # the experiment runner sets false and calls ~/start
    wait_for_subscribers: 2 # ik_solver and rmse_evaluator
    start_delay_s: 2.0       # after the subscribers matched: start-up and discovery of five processes settle first
    # Publish each reference sample 0.5 s before its stamp: with the driver's command_delay_s
    # below, a command may be up to 0.53 s late in transport (five processes at 1024 Hz keep a
    # 2-core machine ~90 % busy, and single processes fall 100-400 ms behind) without changing
    # the motion. The stamps, and so every figure and the measured lag, are those of the
    # schedule: the lead costs nothing in tracking.
    lead_s: 0.5

/**/ik_solver:
  ros__parameters:
    max_step_rad: 0.5       # refuse a solution that jumps more than this from the last command (0 = off)
    quaternion_tolerance: 0.001
    frame_id: base_link

/**/driver:
  ros__parameters:
    mode: sim
    rate_hz: 1024.0
    start_enabled: false
    watchdog_s: 0.5
    # Apply each command at its stamp + 30 ms: scheduling stalls of the five processes on a
    # small machine then do not change the recorded motion (the experiment is reproducible and
    # equals `vs6577 offline`). Set 0 for the lowest latency; the lag grows by this delay.
    command_delay_s: 0.03
    natural_hz: 4.0         # servo bandwidth: the circle lag is 2*damping/(2*pi*natural_hz) = 80 ms
    damping: 1.0
    dead_time_s: 0.0
    backlash_rad: 0.0
    encoder_counts: 0
    noise_rad: 0.0
    seed: 0

/**/fk_publisher:
  ros__parameters:
    frame_id: base_link

/**/rmse_evaluator:
  ros__parameters:
    storage: mcap
    record: true
    publish_error: true
