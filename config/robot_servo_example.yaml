# A stand-in for a real VS-6577's servo: what `vs6577 virtual-to-real` gives the controller
# emulator, so that the "robot" differs from the simulation's default servo (4 Hz, zeta 1, no
# dead time) the way a real arm would: per-joint bandwidths and damping, a transport delay,
# encoder resolution and measurement noise. Replace it by your own guess, or skip the emulator
# and identify a real arm's bag: `vs6577 identify BAG --out servo.yaml`.
servo:
  natural_hz: [3.0, 3.5, 3.2, 5.0, 4.5, 6.0]
  damping: [0.8, 0.9, 0.85, 1.0, 0.75, 1.0]
  dead_time_s: [0.02, 0.02, 0.025, 0.02, 0.02, 0.02]
  encoder_counts: 1048576
  noise_rad: 1.0e-05
  seed: 7
