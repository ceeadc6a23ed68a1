"""``bag_record``: record topics into a rosbag2 bag, with ``ros2 bag record``'s command line.

    bag_record -o DIR [-s mcap|sqlite3] [-b BYTES] [-d SECONDS] (-a | TOPIC ...) [--ros-args ...]

Stops cleanly on SIGINT (Ctrl-C) or SIGTERM: takes what was already delivered, closes the bag
(index and ``metadata.yaml``) and prints the message count of every topic. An output path that
exists or cannot be created is refused before anything starts (exit code 1).
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from datetime import datetime

from aerial_manipulator.dds import apply_dds_defaults
from aerial_manipulator.bag.cli_args import check_topic_names
from aerial_manipulator.bag.errors import BagError
from aerial_manipulator.bag.storage import STORAGE_IDS, BagWriter, check_output_path
from aerial_manipulator.runtime.executor import LeanExecutor

PROG = 'bag_record'


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description='Record ROS 2 topics into a rosbag2 bag '
                                '(mcap or sqlite3), like `ros2 bag record`.')
    p.add_argument('topics', nargs='*', metavar='TOPIC', help='topics to record')
    p.add_argument('-a', '--all', action='store_true', help='record every topic, also those '
                   'that appear later')
    p.add_argument('-o', '--output', metavar='DIR',
                   default=datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S'),
                   help='bag directory to create (must not exist)')
    p.add_argument('-s', '--storage', choices=STORAGE_IDS, default='mcap',
                   help='storage format (default: mcap)')
    p.add_argument('-b', '--max-bag-size', type=int, default=0, metavar='BYTES',
                   help='split into a new file at this size (0 = no split)')
    p.add_argument('-d', '--max-bag-duration', type=float, default=0.0, metavar='SECONDS',
                   help='split into a new file after this span of message time (0 = no split)')
    return p


def parse_args(argv: list[str]) -> argparse.Namespace:
    """Parse this program's own options (``--ros-args`` already removed)."""
    parser = _parser()
    opts = parser.parse_args(argv)
    if opts.all == bool(opts.topics):
        parser.error('give either -a or a list of topics (not both)')
    if opts.max_bag_size < 0 or opts.max_bag_duration < 0:
        parser.error('split limits must be >= 0')
    return opts


def _print_summary(out, meta: dict) -> None:
    info = meta['rosbag2_bagfile_information']
    files = info['relative_file_paths']
    print(f'{PROG}: closed {out} ({info["storage_identifier"]}, {len(files)} file'
          f'{"s" if len(files) != 1 else ""}): {info["message_count"]} messages', flush=True)
    for t in info['topics_with_message_count']:
        md = t['topic_metadata']
        print(f'  {md["name"]}  {md["type"]}  {t["message_count"]}', flush=True)


def _record(argv: list[str], opts: argparse.Namespace, writer: BagWriter,
            stop: threading.Event) -> dict:
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from aerial_manipulator.bag.record import Recorder

    apply_dds_defaults()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node('bag_recorder')
        recorder = Recorder(node, writer, topics=None if opts.all else opts.topics)
        executor = LeanExecutor()
        executor.add_node(node)
        print(f'{PROG}: recording to {writer.path}', flush=True)
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)
        recorder.drain(executor)
        return recorder.close()
    finally:
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``bag_record``; returns the process exit code."""
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if argv is None else argv)
    opts = parse_args(remove_ros_args(argv)[1:])
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        check_topic_names(opts.topics)
        # The bag directory and its first file are created before ROS starts, so a refused
        # path is reported at once and nothing else has happened.
        writer = BagWriter(check_output_path(opts.output), storage=opts.storage,
                           max_bytes=opts.max_bag_size, max_duration_s=opts.max_bag_duration)
        writer.open()
        meta = _record(argv, opts, writer, stop)
    except BagError as exc:
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return 1
    _print_summary(writer.path, meta)
    return 0


if __name__ == '__main__':
    sys.exit(main())
