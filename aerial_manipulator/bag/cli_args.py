"""Command-line helpers shared by the bag tools: ``--ros-args`` handling, topic names."""
from __future__ import annotations

from collections.abc import Sequence

from aerial_manipulator.bag.errors import BagError


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], str]:
    """``(own arguments without argv[0], namespace)`` from a full ``argv``.

    Everything from ``--ros-args`` (to a closing ``--``) is ROS's, as ``rclpy`` parses it;
    the namespace is the value of a ``-r __ns:=NS`` / ``--remap __ns:=NS`` rule among them
    ('' if none), so the offline tools honour the same command line as the nodes.
    """
    from rclpy.utilities import remove_ros_args
    own = remove_ros_args(list(argv))[1:]
    namespace, inside = '', False
    args = list(argv)
    for i, a in enumerate(args):
        if a == '--ros-args':
            inside = True
        elif a == '--':
            inside = False
        elif inside and a in ('-r', '--remap') and i + 1 < len(args):
            name, sep, value = args[i + 1].partition(':=')
            if sep and name == '__ns':
                namespace = value
    return own, namespace


def check_topic_names(topics: Sequence[str]) -> None:
    """Raise :class:`BagError` naming the first topic that is not a valid ROS topic name."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name
    for t in topics:
        try:
            validate_topic_name(t)
        except InvalidTopicNameException:
            raise BagError(f'invalid topic name {t!r}') from None
