"""rclpy nodes around the kinematics core (each module has a main())."""
