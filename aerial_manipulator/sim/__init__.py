"""The simulated vehicle, ROS-free: MuJoCo physics, firmware model, sensors, scenarios."""
