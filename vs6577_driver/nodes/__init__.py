"""The driver node (rclpy) and its serial-mode worker."""
