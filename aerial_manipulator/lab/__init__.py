"""The lab side: motion-capture systems read directly, the URDF of the vehicle (ROS-free)."""
