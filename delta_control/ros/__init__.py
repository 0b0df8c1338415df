"""ROS 2 shells: the two nodes, wire formats, QoS and parameter helpers, message conversion, markers."""
