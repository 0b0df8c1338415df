"""Robot model, free of ROS: parameters, kinematics (Eqs 4-11), dynamics (Eqs 13-21), the scalar path and the DeltaRobot facade."""
