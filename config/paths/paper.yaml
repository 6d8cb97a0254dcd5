# The paper's experiment: home -> circle start -> 5 cm circle -> home, sampled at 1024 Hz.
# `--profile short|paper|paper_sim` picks the durations below; without one, the segments' own (short).
name: paper
start: {pose: {xyz: [0.598, 0.0, 0.790], rpy_deg: [0, 90, 0]}}   # home, q = (0, 0, 90, 0, 0, 0) deg
rate_hz: 1024
profiles:
  short: {transition: 5.0, circle: 20.0, return: 5.0}
  paper: {transition: 22.465, circle: 368.866, return: 39.314}      # the paper's real-robot run
  paper_sim: {transition: 50.0, circle: 360.0, return: 90.0}        # the paper's simulation
segments:
  - name: transition
    move_pose: {xyz: [0.35, 0.0, 0.60], rpy_deg: [0, 180, 0]}
    law: quintic
    duration_s: 5.0
  - name: circle
    circle: {centre: [0.30, 0.0, 0.60], normal: [0, 0, 1], radius: 0.05}
    law: trapezoid
    ramp: 0.05
    duration_s: 20.0
  - name: return
    move_joint: start
    law: quintic
    duration_s: 5.0
