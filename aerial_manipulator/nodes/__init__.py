"""One thin rclpy node per executable; messages become arrays in ``nodes.convert``."""
