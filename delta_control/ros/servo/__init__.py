"""The mujoco_servo node: the MuJoCo Delta behind simulated AC servo drives (node.py), its loop
body over topics (topic_loop.py) or with the controller in its process (composed.py), who may
command and enable the drives (ownership.py), and what it reports (reporter.py)."""
