"""Thesis ch. 2, ROS-free: rotations, quadrotor rigid body and mixing, servo, 2-link arm."""
