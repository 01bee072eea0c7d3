"""The closed loop: scenarios, the MuJoCo world, the crowd, the robot and its planners, one
episode's loop and what it starts from, the metrics, and the avoidability check."""
