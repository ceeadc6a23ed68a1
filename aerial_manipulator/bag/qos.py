"""QoS between rclpy and rosbag2 metadata: the offered profiles a bag stores, and the ones we use.

rosbag2 (Jazzy, metadata version 9) stores, per topic, the list of QoS profiles that the
publishers *offered* when the recorder subscribed (``offered_qos_profiles``). The recorder picks
a subscription that is compatible with every one of them, and the player publishes with a
profile derived from them, as ``ros2 bag`` does:

- reliability: reliable only if every publisher is reliable, else best-effort (a reliable
  reader gets nothing from a best-effort writer);
- durability: transient-local only if every publisher is transient-local, else volatile (a
  transient-local reader is incompatible with a volatile writer);
- history: KEEP_ALL when reliable (no reader-side drop), else KEEP_LAST :data:`RECORD_DEPTH`;
- the player offers reliable unless every recorded publisher was best-effort, and
  transient-local only if every one was (a reliable, transient-local writer serves both kinds
  of reader; offering more than the original would change late-joiner behaviour).

rclpy's and rosbags' policy enums share the rmw integer values, so they convert by value.
"""
from __future__ import annotations

from collections.abc import Sequence

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

#: Reader history depth of a best-effort recording subscription. Deep on purpose: the writer
#: runs in a Python callback that can fall some ms behind a 1 kHz stream (this VM stalls a
#: process for up to ~100 ms); a shallow KEEP_LAST queue would drop samples the middleware
#: had already delivered. Reliable topics are recorded KEEP_ALL instead: a full reader
#: then holds back acknowledgements, so the writer resends rather than the reader dropping.
RECORD_DEPTH = 1000
#: Least history depth of a playback publisher (rmw reports 0 for remote endpoints, and a
#: reliable writer with a short KEEP_LAST queue overwrites unacknowledged samples).
PLAY_DEPTH = 100


def _time(duration: Duration) -> QosTime:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


def to_bag_qos(profile: QoSProfile) -> Qos:
    """Convert an rclpy profile (e.g. a publisher's ``TopicEndpointInfo.qos_profile``)."""
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_time(profile.deadline),
        lifespan=_time(profile.lifespan),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos(offered: Sequence[QoSProfile]) -> QoSProfile:
    """The recording subscription compatible with every offered publisher profile."""
    if not offered:
        raise ValueError('subscription_qos needs at least one offered profile')
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    transient = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reliable else HistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                    else DurabilityPolicy.VOLATILE),
    )


def playback_qos(offered: Sequence[Qos]) -> QoSProfile:
    """The playback publisher profile for a topic recorded with ``offered`` profiles.

    With no stored profile (a bag from another tool), reliable + volatile, depth 100: the
    profile every subscriber matches.
    """
    best_effort = bool(offered) and all(
        q.reliability == QosReliability.BEST_EFFORT for q in offered)
    transient = bool(offered) and all(
        q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    depths = [q.depth for q in offered if q.history == QosHistory.KEEP_LAST and q.depth > 0]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(depths + [PLAY_DEPTH]),
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                    else DurabilityPolicy.VOLATILE),
    )
