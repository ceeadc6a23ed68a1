"""rosbag2 record / play / read with rosbags (mcap default, sqlite3)."""
