"""Thesis 3.5, ROS-free: angular-acceleration complementary filter, mocap checks + velocity."""
