"""What both nodes use: names, QoS, parameters, the lifecycle, spin_node and the entry points,
the in-process bus, the outbox, the wire formats, message conversion, and ffi (every call past
rclpy's Python API, version-checked)."""
