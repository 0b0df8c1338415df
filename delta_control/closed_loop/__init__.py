"""The controller core and the simulated servo wired directly, without ROS: the deterministic
closed loop that tests, benchmarks and the validation tool run."""
