# Delta robot parameters: the ONE source of truth for geometry, masses and limits.
# Paper: Park et al., ISR 2013, Table I (kinematics) and Table II (mass properties).
# SI units throughout (REP-103): metres, kilograms, kg m^2, radians, m/s^2.
# The wildcard node name makes every node of this package (controller, mujoco_servo, ...)
# read the same values:  --ros-args --params-file config/delta.yaml
/**:
  ros__parameters:
    robot:
      # --- Table I: kinematics ---
      a: 0.100            # m, radius of the fixed base (centre to actuated joint axis A_i)
      b: 0.0225           # m, radius of the moving platform (centre to B_i)
      l1: 0.171           # m, length of link 1 (upper arm, A_i to elbow M_i)
      l2: 0.396           # m, length of link 2 (parallelogram rods, M_i to B_i)
      phi: [1.0471975511965976, 3.141592653589793, -1.0471975511965976]  # rad, leg angles +60, 180, -60 deg
      # --- Table II: mass properties ---
      m1: 0.426           # kg, mass of link 1
      m2: 0.069           # kg, HALF the mass of link 2 (one point mass at M_i, one at B_i)
      m_platform: 0.096   # kg, moving platform
      payload: 0.5        # kg, payload carried by the platform (changeable at run time, at most max_payload)
      max_payload: 3.0    # kg, the rated payload (its gravity at home: 2.3 N m per drive of 60)
      l1c: 0.06184        # m, distance from the joint axis to link 1's centre of mass
      I1: 0.00398         # kg m^2, link 1's moment of inertia about the motor axis (39.8e-4)
      gear_ratio: 25.0    # -, gamma
      motor_inertia: 0.000024   # kg m^2, I_m on the motor side (0.24e-4); reflected: gamma^2 I_m
      gravity: 9.81       # m/s^2, along +z (the base frame's z points down)
      # --- names, limits and workspace margins (not in the paper) ---
      joint_names: [joint_1, joint_2, joint_3]
      home: [0.0, 0.0, 0.32]  # m, home platform point (the paper's Fig. 4 lines pass through it)
      theta_min: -0.6981317007977318   # rad (-40 deg): arm stop, arm pointing up
      theta_max: 1.7453292519943295    # rad (+100 deg): arm stop, arm pointing down/inward
      serial_margin: 0.05     # -, min |sin(theta2) sin(theta3)| (arm/rod alignment) for a usable point
      parallel_margin: 0.05   # -, min |det(J_x)| (rods coplanar) for a usable point
      drive_torque_limit: 60.0  # N m, joint-side peak torque of each drive (gear output)
      max_velocity: 50.0        # rad/s, joint speed limit (motor 25 x 50 rad/s ~ 11900 rpm)
      max_acceleration: 2000.0  # rad/s^2, joint acceleration limit
