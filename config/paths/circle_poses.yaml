# Poses replayed from a file (config/paths/circle_poses_100hz.txt, TUM: t x y z qx qy qz qw), as a
# lab replays a recorded or planned path: piecewise linear between poses 10 ms apart, so its speed
# steps at every pose. Feedforward of such a path needs --feedforward-filter (docs/feedforward.md).
name: circle_poses
segments:
  - {name: approach, move_pose: {xyz: [0.35, 0.0, 0.60], rpy_deg: [0, 180, 0]}, duration_s: 3.0}
  - {name: circle, tum: {file: circle_poses_100hz.txt}}
  - {name: home, move_joint: start, duration_s: 3.0}
