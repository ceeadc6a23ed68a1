"""``bag_play``: play a rosbag2 bag, with ``ros2 bag play``'s command line.

    bag_play DIR [-r RATE] [--clock [HZ]] [-l] [--topics TOPIC ...] [--start-offset S]
             [-d S] [--wait-for-subscribers S] [--ros-args ...]

``--wait-for-subscribers S`` (not in ``ros2 bag``) holds playback until every played topic
has a matched subscriber, or S seconds passed; tests use it so that no message is published
before discovery completed. A bag that cannot be read fails with one line on stderr and exit
code 1; SIGINT / SIGTERM stop playback cleanly.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading

from aerial_manipulator.dds import apply_dds_defaults
from aerial_manipulator.bag.cli_args import check_topic_names
from aerial_manipulator.bag.errors import BagError
from aerial_manipulator.bag.play import CLOCK_HZ

PROG = 'bag_play'


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description='Play a rosbag2 bag (mcap or sqlite3) '
                                'with its original timing, like `ros2 bag play`.')
    p.add_argument('bag', metavar='DIR', help='bag directory')
    p.add_argument('-r', '--rate', type=float, default=1.0, help='rate factor (default 1)')
    p.add_argument('--clock', type=float, nargs='?', const=CLOCK_HZ, default=0.0, metavar='HZ',
                   help=f'publish /clock at HZ (default {CLOCK_HZ:g}) for use_sim_time nodes')
    p.add_argument('-l', '--loop', action='store_true', help='loop until stopped')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    p.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                   help='start this many seconds into the bag')
    p.add_argument('-d', '--delay', type=float, default=0.0, metavar='S',
                   help='sleep this long before playing, s')
    p.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='S',
                   help='wait up to S seconds for every topic to have a subscriber')
    return p


def _play(argv: list[str], opts: argparse.Namespace, stop: threading.Event) -> dict[str, int]:
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from aerial_manipulator.bag.play import PlayOptions, Player, wait_for_subscribers

    options = PlayOptions(rate=opts.rate, topics=tuple(opts.topics) if opts.topics else None,
                          start_offset_s=opts.start_offset, clock_hz=opts.clock,
                          loop=opts.loop)
    apply_dds_defaults()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    try:
        player = Player(Node('bag_player'), opts.bag, options)
        if opts.wait_for_subscribers > 0 and not wait_for_subscribers(
                list(player.publishers.values()), timeout_s=opts.wait_for_subscribers,
                stop=stop):
            print(f'{PROG}: warning: not every topic has a subscriber yet; playing anyway',
                  file=sys.stderr)
        if opts.delay > 0:
            stop.wait(opts.delay)
        return player.play(stop)
    finally:
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``bag_play``; returns the process exit code."""
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if argv is None else argv)
    opts = _parser().parse_args(remove_ros_args(argv)[1:])
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        check_topic_names(opts.topics or [])
        counts = _play(argv, opts, stop)
    except BagError as exc:
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return 1
    total = sum(counts.values())
    print(f'{PROG}: published {total} messages from {opts.bag}', flush=True)
    for topic, n in counts.items():
        print(f'  {topic}  {n}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
