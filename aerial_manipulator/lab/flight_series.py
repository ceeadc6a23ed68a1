"""What ``live_view`` shows, from the graph's messages (ROS-free: rclpy and rosbags messages
have the same field names, so the live graph and a bag feed one :class:`FlightSeries`).

Signals (time = the message's header stamp, s; pitch θ > 0 nose down about +y_B, the sign
convention of :mod:`aerial_manipulator.model.manipulator`):

=================  ==============================  =========================================
signal             from (relative topic)           value
=================  ==============================  =========================================
``pitch``          ``imu``                         θ of the onboard attitude (ZYX), rad
``pitch_ref``      ``control/attitude_reference``  vector.y, rad
``pos_error``      ``mocap/pose`` − ``cmd/pose``   ‖p − p_sp‖, m
``u_ff``           ``control/feedforward``         torque.y, N·m
``u_a``            ``control/l1``                  torque.y, N·m
``sigma_hat``      ``l1/disturbance``              torque.y (σ̂ as torque), N·m
``joint1/2``       ``arm/joint_states``            body-relative angles, rad
=================  ==============================  =========================================

The 3D scene takes the latest pose (``mocap/pose``, quaternion (x, y, z, w)), setpoint and
joint angles (:class:`Snapshot`).
"""
from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from aerial_manipulator.model.rotation import quat_to_euler_zyx

TOPICS = ('mocap/pose', 'cmd/pose', 'imu', 'control/attitude_reference',
          'control/feedforward', 'control/l1', 'l1/disturbance', 'arm/joint_states')
SIGNALS = ('pitch', 'pitch_ref', 'pos_error', 'u_ff', 'u_a', 'sigma_hat', 'joint1', 'joint2')
_TORQUE = {'control/feedforward': 'u_ff', 'control/l1': 'u_a', 'l1/disturbance': 'sigma_hat'}


def _stamp_s(msg) -> float:
    st = msg.header.stamp
    return st.sec + st.nanosec * 1e-9


def _xyz(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=float)


def _quat(q) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w], dtype=float)


@dataclass
class Snapshot:
    """The latest vehicle pose (world, m; quaternion x, y, z, w), setpoint and joints."""

    position: np.ndarray | None = None
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    setpoint: np.ndarray | None = None
    joints: np.ndarray = field(default_factory=lambda: np.zeros(2))
    t_s: float = 0.0
    messages: int = 0


class FlightSeries:
    """The last ``window_s`` of every signal, and the latest :class:`Snapshot` (thread-safe:
    the ROS callbacks add, the page's update loop reads)."""

    def __init__(self, window_s: float = 10.0, max_samples: int = 20000) -> None:
        self.window_s = window_s
        self._data = {s: deque(maxlen=max_samples) for s in SIGNALS}
        self.snapshot = Snapshot()
        self._lock = threading.Lock()

    def clear(self) -> None:
        with self._lock:
            for d in self._data.values():
                d.clear()
            self.snapshot = Snapshot()

    def add_message(self, topic: str, msg) -> None:
        """One message of ``topic`` (relative name, one of :data:`TOPICS`)."""
        t = _stamp_s(msg)
        with self._lock:
            snap = self.snapshot
            snap.messages += 1
            snap.t_s = max(snap.t_s, t)
            if topic == 'mocap/pose':
                snap.position = _xyz(msg.pose.position)
                snap.quaternion = _quat(msg.pose.orientation)
                if snap.setpoint is not None:
                    self._add('pos_error', t, float(np.linalg.norm(snap.position - snap.setpoint)))
            elif topic == 'cmd/pose':
                snap.setpoint = _xyz(msg.pose.position)
            elif topic == 'imu':
                self._add('pitch', t, float(quat_to_euler_zyx(_quat(msg.orientation))[1]))
            elif topic == 'control/attitude_reference':
                self._add('pitch_ref', t, float(msg.vector.y))
            elif topic in _TORQUE:
                self._add(_TORQUE[topic], t, float(msg.wrench.torque.y))
            elif topic == 'arm/joint_states' and len(msg.position) >= 2:
                snap.joints = np.array(msg.position[:2], dtype=float)
                self._add('joint1', t, float(msg.position[0]))
                self._add('joint2', t, float(msg.position[1]))

    def _add(self, name: str, t: float, value: float) -> None:
        d = self._data[name]
        if d and t < d[-1][0]:           # a new run (bag looped, sim restarted): start over
            d.clear()
        d.append((t, value))

    def chart(self, names, n: int = 200) -> tuple[np.ndarray, ...]:
        """(t, *values) of ``names`` on one grid of ``n`` points, for one uPlot: t in s
        relative to the newest sample, over the last window or from where every signal that
        has data began, whichever is later (uPlot's scales break on NaN, so no gaps); a
        signal without data is 0 (:meth:`missing` names it for the page)."""
        with self._lock:
            series = [np.array(self._data[s], dtype=float).reshape(-1, 2) for s in names]
            now = self.snapshot.t_s
        starts = [s[0, 0] for s in series if len(s) >= 2]
        start = min(max([now - self.window_s, *starts]), now - 1e-3)   # never zero-width
        grid = np.linspace(start, now, n)
        out = [grid - now]
        for s in series:
            out.append(np.interp(grid, s[:, 0], s[:, 1]) if len(s) >= 2 else np.zeros(n))
        return tuple(out)

    def missing(self) -> list[str]:
        """Signals with no data yet (their topics not heard)."""
        with self._lock:
            return [s for s, d in self._data.items() if len(d) < 2]

    def counts(self) -> dict[str, int]:
        with self._lock:
            return {s: len(d) for s, d in self._data.items()}
