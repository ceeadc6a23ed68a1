"""Thesis ch. 3, ROS-free: baseline PI cascade, geometric SE(3), feedforward, L1."""
