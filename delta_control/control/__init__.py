"""Control, free of ROS: PID, trajectories, admission and the tick, deadline loops."""
