"""One thin rclpy node per executable; messages become arrays in ``runtime.convert``."""
