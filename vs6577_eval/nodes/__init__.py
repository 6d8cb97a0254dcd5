"""rclpy nodes of the evaluation: the evaluator (records the bag, writes the report) and the experiment runner."""
