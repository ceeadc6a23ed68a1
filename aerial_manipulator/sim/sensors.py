"""Simulated sensors and radio link: IMU, Vicon, latency queues. All noise from one seeded
``numpy.random.Generator``, drawn in fixed-size blocks so equal seeds give identical streams.

* **IMU** (:class:`Imu`), body frame at the airframe's centre: gyro (rad/s) and accelerometer
  specific force (m/s²) from MuJoCo's ``gyro``/``accelerometer`` sensors, plus a constant bias
  and white noise of standard deviation ``density · √rate`` per sample.
* **Vicon** (:class:`Mocap`): pose samples at ``mocap.rate_hz`` (capture time on the physics
  grid), position noise (m, world) and a small random rotation (rad) applied to the attitude;
  delivered ``latency_s`` after capture; none captured inside a dropout window.
* **Link** (:class:`DelayLine`): anything put in at time t comes out at t + latency, in order.
"""
from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np

_BLOCK = 4096


class ImuSample(NamedTuple):
    """One IMU sample: stamp s; gyro rad/s and accel m/s² (specific force), body frame."""

    stamp: float
    gyro: tuple[float, float, float]
    accel: tuple[float, float, float]


class MocapPose(NamedTuple):
    """One Vicon pose: capture stamp s; position m (world); quaternion (x, y, z, w)."""

    stamp: float
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]


class NoiseBlock:
    """Standard normal draws served one vector at a time, refilled in blocks of 4096.

    ``next()`` returns the next ``width`` numbers; ``draw`` is the same as a bound built-in
    (no Python frame per call, for the 1 kHz IMU)."""

    def __init__(self, rng: np.random.Generator, width: int) -> None:
        self.draw = _rows(rng, width).__next__

    def next(self) -> list[float]:
        """The next ``width`` standard normal numbers."""
        return self.draw()


def _rows(rng: np.random.Generator, width: int):
    while True:
        yield from rng.standard_normal((_BLOCK, width)).tolist()


class Imu:
    """Noisy, biased IMU at ``imu.rate_hz`` (see module doc)."""

    def __init__(self, imu_cfg, rng: np.random.Generator) -> None:
        rate = imu_cfg.rate_hz
        self.period_s = 1.0 / rate
        self._sg = imu_cfg.gyro_noise_density_rad_s_sqrt_hz * math.sqrt(rate)
        self._sa = imu_cfg.accel_noise_density_m_s2_sqrt_hz * math.sqrt(rate)
        self._bg = tuple(imu_cfg.gyro_bias_rad_s)
        self._ba = tuple(imu_cfg.accel_bias_m_s2)
        self._draw = NoiseBlock(rng, 6).draw

    def sample(self, stamp: float, sensordata) -> ImuSample:
        """Measure from MuJoCo ``sensordata`` (gyro 0:3, accelerometer 3:6).

        The sample holds Python floats (numpy scalars would make every downstream operation
        of the 1 kHz estimator ~10× slower)."""
        n = self._draw()
        s0, s1, s2, s3, s4, s5 = sensordata[0:6].tolist()
        sg, sa, bg, ba = self._sg, self._sa, self._bg, self._ba
        return ImuSample(stamp,
                         (s0 + bg[0] + sg * n[0], s1 + bg[1] + sg * n[1], s2 + bg[2] + sg * n[2]),
                         (s3 + ba[0] + sa * n[3], s4 + ba[1] + sa * n[4], s5 + ba[2] + sa * n[5]))


def _quat_mul(a, b):
    """Hamilton product of quaternions in (x, y, z, w) order."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


class Mocap:
    """Vicon at ``mocap.rate_hz`` with noise, latency and dropout windows (see module doc)."""

    def __init__(self, mocap_cfg, rng: np.random.Generator) -> None:
        self.period_s = 1.0 / mocap_cfg.rate_hz
        self._sp, self._sr = mocap_cfg.position_noise_m, mocap_cfg.attitude_noise_rad
        self._windows = tuple((s, s + d) for s, d in zip(mocap_cfg.dropout_starts_s,
                                                        mocap_cfg.dropout_durations_s))
        self._noise = NoiseBlock(rng, 6)
        self.out = DelayLine(mocap_cfg.latency_s)
        self.reset()

    def reset(self) -> None:
        """Forget pending samples; the next capture is at t = 0."""
        self._k = 0
        self.next_capture_s = 0.0
        self.out.clear()

    def due(self, time_s: float) -> bool:
        """True when a capture is due at ``time_s`` (first physics step at/after k/rate);
        ``next_capture_s`` (s) is that k/rate, for callers that test it inline."""
        return time_s + 1e-9 >= self.next_capture_s

    def capture(self, time_s: float, position, quat_xyzw) -> None:
        """Take the due sample (unless in a dropout window) and queue it for delivery."""
        self._k += 1
        self.next_capture_s = self._k * self.period_s
        for lo, hi in self._windows:
            if lo <= time_s < hi:
                return
        n = self._noise.next()
        sp, sr = self._sp, self._sr
        pos = (position[0] + sp * n[0], position[1] + sp * n[1], position[2] + sp * n[2])
        rx, ry, rz = 0.5 * sr * n[3], 0.5 * sr * n[4], 0.5 * sr * n[5]
        dq = (rx, ry, rz, math.sqrt(max(0.0, 1.0 - rx * rx - ry * ry - rz * rz)))
        self.out.put(time_s, MocapPose(time_s, pos, _quat_mul(quat_xyzw, dq)))


class DelayLine:
    """FIFO with a fixed latency: ``put(t, x)`` is returned by ``pop_due(t')`` once
    ``t' ≥ t + latency`` (to within 1 ns, so physics-grid times are exact).

    ``next_s`` is the delivery time of the oldest pending item (s; ``inf`` when empty), so a
    hot loop can test ``t + 1e-9 >= line.next_s`` before calling :meth:`pop_due`."""

    def __init__(self, latency_s: float) -> None:
        self.latency_s = float(latency_s)
        self._q: deque = deque()
        self.next_s = math.inf

    def put(self, time_s: float, item) -> None:
        """Queue ``item`` sent at ``time_s``."""
        due = time_s + self.latency_s
        if not self._q:
            self.next_s = due
        self._q.append((due, item))

    def pop_due(self, time_s: float) -> list:
        """All items whose delivery time has come, oldest first."""
        q = self._q
        out = []
        while q and q[0][0] <= time_s + 1e-9:
            out.append(q.popleft()[1])
        self.next_s = q[0][0] if q else math.inf
        return out

    def clear(self) -> None:
        """Drop everything pending."""
        self._q.clear()
        self.next_s = math.inf

    def __len__(self) -> int:
        return len(self._q)
