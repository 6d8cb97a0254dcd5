# A pick-and-place cycle: above the pick, down, grip, up, across in joint space, down, release, up, home.
name: pick_and_place
start: home
segments:
  - {name: above_pick, move_pose: {xyz: [0.40, -0.15, 0.55], rpy_deg: [0, 180, 0]}, speed: 0.4, accel: 0.4}
  - {name: descend_pick, line: {xyz: [0.40, -0.15, 0.45]}, speed: 0.1, accel: 0.5}
  - {name: grip, dwell: {}, duration_s: 0.5}
  - {name: lift_pick, line: {xyz: [0.40, -0.15, 0.55]}, speed: 0.1, accel: 0.5}
  - {name: across, move_pose: {xyz: [0.40, 0.15, 0.55], rpy_deg: [0, 180, 90]}, speed: 0.4, accel: 0.4}
  - {name: descend_place, line: {xyz: [0.40, 0.15, 0.45]}, speed: 0.1, accel: 0.5}
  - {name: release, dwell: {}, duration_s: 0.5}
  - {name: lift_place, line: {xyz: [0.40, 0.15, 0.55]}, speed: 0.1, accel: 0.5}
  - {name: home, move_joint: start, speed: 0.4, accel: 0.4}
