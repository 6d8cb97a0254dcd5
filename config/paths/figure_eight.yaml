# A figure-eight of two 4 cm circles that touch at (0.35, 0, 0.60), the second turned the other way.
name: figure_eight
start: home
segments:
  - {name: approach, move_pose: {xyz: [0.35, 0.0, 0.60], rpy_deg: [0, 180, 0]}, duration_s: 5.0}
  - {name: loop_1, circle: {centre: [0.31, 0.0, 0.60], radius: 0.04}, duration_s: 8.0, ramp: 0.1}
  - {name: loop_2, arc: {centre: [0.39, 0.0, 0.60], radius: 0.04, angle_deg: -360}, duration_s: 8.0, ramp: 0.1}
  - {name: home, move_joint: start, duration_s: 5.0}
