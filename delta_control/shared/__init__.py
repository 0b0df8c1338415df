"""The vocabulary every layer shares: the states of the controller and the drives, how a
trajectory ended, and the parameter-table machinery (no ROS, no numerics)."""
