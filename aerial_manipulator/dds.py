"""DDS settings every program of the package starts with (before ``rclpy.init``).

The user's environment always wins: a variable already set is left as it is.
"""
from __future__ import annotations

import os

#: Fast DDS settings the package's programs default to; the user's environment wins.
#: ``RMW_FASTRTPS_PUBLICATION_MODE``: rmw_fastrtps publishes asynchronously by default (the
#: sample is handed to a writer thread that sends it), one more thread hand-off and wake-up
#: per hop; synchronous mode sends from the publishing call. For the graph's small, frequent
#: messages that roughly halved the rclpy ping-pong round trip here (2.4–3.3 → 1.0 ms on a
#: loaded machine, ``bench_pingpong`` with each mode) and raised the lockstep real-time
#: factor across processes from 0.30 to 0.46 (same load). The cost: a publish call blocks for
#: the send, which matters only for large messages.
DDS_DEFAULTS = {'RMW_FASTRTPS_PUBLICATION_MODE': 'SYNCHRONOUS'}


def apply_dds_defaults(env=None) -> None:
    """Set :data:`DDS_DEFAULTS` in ``env`` (default ``os.environ``) where not already set;
    call before ``rclpy.init`` (Fast DDS reads them when the participant is created)."""
    env = os.environ if env is None else env
    for key, value in DDS_DEFAULTS.items():
        env.setdefault(key, value)
