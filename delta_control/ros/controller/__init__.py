"""The controller node (node.py): its loop (loop.py), the links to its drives (topic_link.py, or
in_process.py with drive_client.py / the bus), targets in (target_intake.py,
follow_joint_trajectory.py), the enable, reset and stop sequences (drive_sequences.py), and what
it tells its users (status.py, controller_state.py, robot_model.py, markers.py)."""
