"""Which nodes the ``composed`` executable can run: name → ``'module:Class'``, imported lazily.

Every class here is constructed as ``Class(context=..., check_unknown=...)`` and returns an
``rclpy`` Node (the :class:`~aerial_manipulator.runtime.common.GraphNode` signature). Another
module adds its node by adding one line here; nothing else needs to change.
"""
from __future__ import annotations

import importlib

NODES: dict[str, str] = {
    'mocap_node': 'aerial_manipulator.nodes.mocap_node:MocapNode',
    'accel_estimator_node': 'aerial_manipulator.nodes.accel_estimator_node:AccelEstimatorNode',
    'feedforward_node': 'aerial_manipulator.nodes.feedforward_node:FeedforwardNode',
    'l1_node': 'aerial_manipulator.nodes.l1_node:L1Node',
    'sim_node': 'aerial_manipulator.nodes.sim_node:SimNode',
}
# The graph's ground-side nodes (always available), then sim_node when its module exists.
DEFAULT = ('mocap_node', 'accel_estimator_node', 'feedforward_node', 'l1_node', 'sim_node')


def load(name: str):
    """The node class registered as ``name``; KeyError / ImportError say what is missing."""
    if name not in NODES:
        raise KeyError(f'unknown node {name!r} (known: {sorted(NODES)})')
    module, _, cls = NODES[name].partition(':')
    return getattr(importlib.import_module(module), cls)


def available(names=DEFAULT) -> list[str]:
    """Those of ``names`` whose module can be imported."""
    out = []
    for n in names:
        try:
            load(n)
        except ImportError:
            continue
        out.append(n)
    return out
