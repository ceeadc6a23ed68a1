"""rosbag2 record / play / read / offline re-run with rosbags (mcap default, sqlite3).

Modules: :mod:`.storage` (``BagWriter``: rosbag2 v9 bags, split by size/duration),
:mod:`.qos` (offered QoS ↔ rclpy, the recorder's and player's profiles), :mod:`.record`
(``Recorder``), :mod:`.play` (``Player``, ``PlayOptions``), :mod:`.reader` (``open_bag``,
``read_topics``, ``to_array``, ``stamps_ns``), :mod:`.rerun` (``Rerun``, ``load_inputs``,
``write_bag``, ``write_csv``), and the console scripts ``bag_record`` (:mod:`.record_cli`),
``bag_play`` (:mod:`.play_cli`), ``bag_rerun`` (:mod:`.rerun_cli`).
"""
