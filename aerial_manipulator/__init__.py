"""aerial_manipulator: a quadrotor with a 2-link servo arm, flown under motion capture.

Data flow (sensor -> estimate -> command), one sub-package a stage:

    mocap pose --estimation.mocap--> odom --+
    imu (gyro) --estimation.angular_acceleration--> pitch acceleration
    arm/command --model.servo--> joint angles/rates --control.feedforward--> u_ff
    integrators, attitude --control.l1--> u_a                           |
    u_ff + u_a + baseline (control.pi_baseline / control.geometric) --> model.mixing --> rotors

``model``, ``control``, ``estimation`` and ``sim`` are ROS-free (numpy/scipy/mujoco);
``nodes`` are the thin rclpy adapters, ``bag`` and ``crazyflie`` the I/O.
"""
__version__ = '0.1.0'
