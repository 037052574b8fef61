"""Training data: bags read and written, the alignment rule, datasets and their splits, excitation,
collection from the simulator, playback.  No rclpy, no torch."""
