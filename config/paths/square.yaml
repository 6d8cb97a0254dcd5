# A 10 cm square in the horizontal plane, tool pointing down, at 50 mm/s with smooth corners.
name: square
start: home
segments:
  - {name: approach, move_pose: {xyz: [0.35, -0.05, 0.60], rpy_deg: [0, 180, 0]}, speed: 0.3, accel: 0.3}
  - {name: side_1, line: {xyz: [0.35, 0.05, 0.60]}, speed: 0.05, accel: 0.25}
  - {name: side_2, line: {xyz: [0.25, 0.05, 0.60]}, speed: 0.05, accel: 0.25}
  - {name: side_3, line: {xyz: [0.25, -0.05, 0.60]}, speed: 0.05, accel: 0.25}
  - {name: side_4, line: {xyz: [0.35, -0.05, 0.60]}, speed: 0.05, accel: 0.25}
  - {name: home, move_joint: start, speed: 0.3, accel: 0.3}
