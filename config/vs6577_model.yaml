# Denso VS-6577 as an OPW-class arm in standard DH (theta_i = q_i + offset_i).
# Load another arm of the same family with vs6577_kinematics.load_model(path).
robot:
  name: denso_vs6577
  dh:
    - {d: 0.335, a: 0.075, alpha_deg: -90, offset_deg: 0}
    - {d: 0.0,   a: 0.365, alpha_deg: 0,   offset_deg: -90}
    - {d: 0.0,   a: 0.090, alpha_deg: -90, offset_deg: -90}
    - {d: 0.405, a: 0.0,   alpha_deg: 90,  offset_deg: 0}
    - {d: 0.0,   a: 0.0,   alpha_deg: -90, offset_deg: 0}
    - {d: 0.118, a: 0.0,   alpha_deg: 0,   offset_deg: 180}
  limits_deg: [[-170, 170], [-100, 135], [-119, 169], [-190, 190], [-120, 120], [-360, 360]]
  # Safety bounds for streaming clients (deg/s, deg/s^2): conservative defaults, set your controller's.
  velocity_deg: [328, 300, 375, 375, 375, 600]
  acceleration_deg: [1200, 1200, 1500, 1800, 1800, 2400]
  home_deg: [0, 0, 90, 0, 0, 0]
  tool: {xyz: [0, 0, 0], rpy_deg: [0, 0, 0]}
