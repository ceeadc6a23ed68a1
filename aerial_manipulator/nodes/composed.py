"""``composed``: several of the graph's nodes in one process on one executor.

Like rclcpp components: ``composed --nodes mocap_node,feedforward_node --ros-args …`` builds
each chosen node (names from :mod:`.registry`; default all of them whose module exists) on
one single-threaded executor (:class:`~.executor.LeanExecutor`), so messages between them
skip a process hop and the graph is one PID. ``--ros-args`` (namespace, remaps, ``-p``,
``--params-file``) apply to every node; a per-node section of a parameter file
(``/**/feedforward_node:``) reaches only that node, and an override is refused as unknown
only if no node in the process declares it.

Messages between the process' own nodes are delivered in-process, without DDS
(:mod:`.intra`; ``--intra-process off`` sends them through DDS as between processes).
Subscribers outside the process still receive every topic.
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

from rclpy.utilities import remove_ros_args

from aerial_manipulator.runtime import registry
from aerial_manipulator.runtime.common import EXIT_REFUSED, run


def parse(argv: Sequence[str]) -> tuple[list[str], bool]:
    """The node names from ``--nodes a,b,c`` (default: every available node) and whether
    ``--intra-process`` is on (default)."""
    ap = argparse.ArgumentParser(prog='composed', description=__doc__.splitlines()[0])
    ap.add_argument('--nodes', default='',
                    help=f'comma-separated, from {sorted(registry.NODES)}; default all '
                         'available')
    ap.add_argument('--intra-process', choices=('on', 'off'), default='on',
                    help='deliver messages between these nodes in-process (default on)')
    ns = ap.parse_args(remove_ros_args(list(argv))[1:])
    names = [n.strip() for n in ns.nodes.split(',') if n.strip()] or registry.available()
    if len(set(names)) != len(names):
        ap.error(f'--nodes lists a node twice: {names}')
    return names, ns.intra_process == 'on'


def main(argv: Sequence[str] | None = None) -> None:
    argv = list(sys.argv if argv is None else argv)
    names, intra_process = parse(argv)
    try:
        factories = [registry.load(n) for n in names]
    except (KeyError, ImportError) as exc:
        print(f'composed: refused to start: {exc}', file=sys.stderr)
        sys.exit(EXIT_REFUSED)
    sys.exit(run(factories, argv, prog='composed', intra_process=intra_process))


if __name__ == '__main__':
    main()
