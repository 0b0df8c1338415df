# control_msgs (jazzy branch, 5.x) JointTolerance: the amount position, velocity and acceleration
# may vary from the setpoints. 0: unspecified (the controller's default); -1: not checked.
string name
float64 position  # rad or m
float64 velocity  # rad/s or m/s
float64 acceleration  # rad/s^2 or m/s^2
