# vs6577 identify's model of an uncompensated run on the controller emulator's default servo over
# Ethernet slave mode (vs6577 experiment --emulator tcp --out robot; vs6577 identify robot/bag
# --out FILE, 2026-12-22): the model a lab shapes for on that link (test_trajectory_topic.py).
servo:
  natural_hz: [3.9769304, 7.0200724, 6.8831837, 6.8831837, 6.9567888, 4.1876653]
  damping: [0.99956018, 1.440007, 1.4194574, 1.4194574, 1.4310478, 1.0266246]
  dead_time_s: [0.0029462974, 0.017620959, 0.017265561, 0.017265561, 0.017427812, 0.0049159927]
  encoder_counts: [0, 0, 0, 0, 0, 0]
  noise_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  velocity_limit: [5.7246799, 5.2359878, 6.5449847, 6.5449847, 6.5449847, 10.471976]
  acceleration_limit: [20.943951, 20.943951, 26.179939, 31.415927, 31.415927, 41.887902]
