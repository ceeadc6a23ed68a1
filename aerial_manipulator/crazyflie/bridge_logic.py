"""The bridge's decisions, free of ROS and cflib: what to send, when, and what the logs mean.

* :class:`AugmentationMixer` — the latest feedforward and L1 torques (each dropped to zero
  once older than its timeout) and the latest servo command, into one
  :class:`~aerial_manipulator.crazyflie.appchannel_packet.AugmentationCommand` per tick.
* :class:`SentFeedforward` — the feedforward part of each app packet sent, by sequence
  number, so the logged ``amctl.seq`` says which feedforward is inside a logged moment.
* :class:`RateGate` — decimation: at most one event per period.
* :class:`SetpointGuard` — position setpoints from ``cmd/pose``, taken only while the pose
  feed (``odom``) is fresh; a lost feed → hold, then a controlled landing from the vehicle's
  own estimate, latched, touchdown → disarm
  (:class:`~aerial_manipulator.sim.failsafe.MocapFailsafe`).
* :class:`VehicleClock` — the vehicle's log timestamps to node-clock stamps, so that every
  topic sampled at one vehicle tick carries one stamp (the graph's stamp matchers pair
  ``imu`` with the integrator topics by equal stamps).
* :class:`ImuAssembler` — the gyro, accelerometer and attitude of one vehicle tick (logged
  in different blocks, which arrive in any order) into one ``imu`` sample.
* :func:`vehicle_values` — log units (deg/s, g) to SI (rad/s, m/s²).

Times are the node clock's, s.
"""
from __future__ import annotations

import math

import numpy as np

from aerial_manipulator.checks import finite_array, positive_scalar
from aerial_manipulator.crazyflie.appchannel_packet import AugmentationCommand
from aerial_manipulator.errors import ConfigError
from aerial_manipulator.sim.failsafe import FailsafeParams, MocapFailsafe

G_M_S2 = 9.80665


class AugmentationMixer:
    """Sum of the fresh augmentation torques (N·m, body frame) and the servo command (rad)."""

    def __init__(self, *, torque_timeout_s: float) -> None:
        self.torque_timeout_s = positive_scalar('torque_timeout_s', torque_timeout_s)
        self._torques: dict[str, tuple[float, np.ndarray]] = {}
        self._stamps: dict[str, int] = {}
        self._completed = -1
        self._servo: np.ndarray | None = None
        self._seq = 0
        self.stale_drops = 0

    def set_torque(self, source: str, t_s: float, torque_nm, stamp_ns: int | None = None
                   ) -> bool:
        """The latest torque of ``source`` ('feedforward' or 'l1'), received at ``t_s``,
        computed from the vehicle sample stamped ``stamp_ns``. True when it completes that
        stamp: every fresh source now holds its torque of that sample, the first time — the
        moment to send a packet whatever the rate gate says (the sources of one tick arrive
        a few ms apart; a gate closed by the first would hold the second back a whole
        tick, a 10 ms longer loop delay for it)."""
        self._torques[source] = (t_s, finite_array(f'{source} torque', torque_nm, (3,)))
        if stamp_ns is None:
            self._stamps.pop(source, None)
            return False
        self._stamps[source] = int(stamp_ns)
        if int(stamp_ns) <= self._completed or any(
                self._stamps.get(s) != int(stamp_ns) for s in self.fresh_sources(t_s)):
            return False
        self._completed = int(stamp_ns)
        return True

    def set_servos(self, angles_rad) -> None:
        """The latest body-relative servo command (joint1, joint2), rad."""
        self._servo = finite_array('arm command', angles_rad, (2,))

    def torque(self, t_s: float) -> np.ndarray:
        """Sum of the sources no older than the timeout at ``t_s``."""
        total = np.zeros(3)
        for source, (t_rx, tau) in list(self._torques.items()):
            if self._fresh(t_s, t_rx):
                total += tau
            else:
                del self._torques[source]
                self.stale_drops += 1
        return total

    def part(self, source: str, t_s: float) -> np.ndarray:
        """The torque of one source in the sum at ``t_s`` (zero if absent or stale), N·m."""
        t_rx, tau = self._torques.get(source, (-math.inf, np.zeros(3)))
        return tau.copy() if self._fresh(t_s, t_rx) else np.zeros(3)

    def fresh_sources(self, t_s: float) -> list[str]:
        return sorted(s for s, (t, _) in self._torques.items() if self._fresh(t_s, t))

    def _fresh(self, t_s: float, t_rx: float) -> bool:
        return t_s - t_rx <= self.torque_timeout_s

    def command(self, t_s: float, *, ack: bool = False) -> AugmentationCommand:
        """The next packet: torque valid always (zero once stale), servos once commanded."""
        self._seq = (self._seq + 1) & 0xFFFF
        servo = (0.0, 0.0) if self._servo is None else tuple(float(v) for v in self._servo)
        return AugmentationCommand(self._seq, tuple(float(v) for v in self.torque(t_s)), servo,
                                   torque_valid=True, servos_valid=self._servo is not None,
                                   ack_requested=ack)


class SentFeedforward:
    """The feedforward torque (N·m) of the last ``keep`` app packets, by their 16-bit seq.

    The vehicle logs the seq of the packet whose torque is in force (``amctl.seq``); the
    feedforward inside that tick's moment is the one sent with it. A seq not remembered
    (before the first packet, or older than ``keep`` packets) reads as zero."""

    def __init__(self, keep: int = 512) -> None:
        if not 1 <= int(keep) < 0x8000:
            raise ConfigError(f'keep = {keep}: expected 1 .. 32767 packets')
        self.keep = int(keep)
        self._by_seq: dict[int, np.ndarray] = {}

    def sent(self, seq: int, feedforward_nm) -> None:
        self._by_seq[seq & 0xFFFF] = finite_array('feedforward', feedforward_nm, (3,))
        self._by_seq.pop((seq - self.keep) & 0xFFFF, None)

    def applied(self, seq: int) -> np.ndarray:
        return self._by_seq.get(int(seq) & 0xFFFF, np.zeros(3))


class RateGate:
    """Lets an event through at most once per ``1 / rate_hz`` (with 5 % slack for jitter)."""

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / positive_scalar('rate_hz', rate_hz)
        self._last = -math.inf

    def ready(self, t_s: float) -> bool:
        if t_s - self._last >= 0.95 * self.period_s:
            self._last = t_s
            return True
        return False


class SetpointGuard:
    """Position target (x, y, z m world, yaw rad), and the landing when the pose feed is lost.

    A ``cmd/pose`` target is accepted only while ``odom`` is fresh (no older than
    ``odom_timeout_s``): a target sent before the feed is up is refused, as is any target
    while a failsafe landing is latched. While the feed is fresh the target goes out. Once it
    is stale, :class:`~aerial_manipulator.sim.failsafe.MocapFailsafe` decides (the policy the
    simulator's fault cases show safe): the target is held until ``failsafe.hold_s`` after the
    last odom (the vehicle dead-reckons meanwhile), then a descent at
    ``failsafe.land_rate_m_s`` from the vehicle's own position estimate, latched (a
    returning feed does not resume the mission); touchdown → ``'landed'``: nothing is sent
    and the caller disarms. Only :meth:`rearm` (the operator arming again) clears the latch.

    :meth:`state` is ``'idle'`` (no target), ``'nominal'``, ``'holding'`` (odom stale, target
    kept), ``'landing'`` or ``'landed'``. Times are the node clock's, s.
    """

    def __init__(self, *, odom_timeout_s: float,
                 failsafe: FailsafeParams = FailsafeParams()) -> None:
        self.odom_timeout_s = positive_scalar('odom_timeout_s', odom_timeout_s)
        if failsafe.hold_s <= self.odom_timeout_s:
            raise ConfigError(f'failsafe hold_s ({failsafe.hold_s} s) must exceed '
                              f'odom_timeout_s ({self.odom_timeout_s} s)')
        self._failsafe_params = failsafe
        self.rearm()
        self._last_odom = -math.inf
        self.landings = 0

    def rearm(self) -> None:
        """Clear a latched landing and the target (the operator re-armed the vehicle)."""
        self.failsafe = MocapFailsafe(self._failsafe_params)
        self.failsafe.on_pose(getattr(self, '_last_odom', -math.inf))
        self.target: tuple[float, float, float, float] | None = None

    @property
    def latched(self) -> bool:
        return self.failsafe.state in ('landing', 'landed')

    def odom(self, t_s: float) -> None:
        self._last_odom = t_s
        self.failsafe.on_pose(t_s)

    def odom_fresh(self, t_s: float) -> bool:
        return t_s - self._last_odom <= self.odom_timeout_s

    def set_target(self, position, yaw_rad: float, t_s: float) -> bool:
        """Take ``cmd/pose`` as the target; False (refused) without fresh odom or latched."""
        x, y, z = finite_array('cmd/pose position', position, (3,)).tolist()
        if self.latched or not self.odom_fresh(t_s):
            return False
        self.target = (x, y, z, float(yaw_rad))
        return True

    def state(self, t_s: float) -> str:
        if self.latched:
            return self.failsafe.state
        if self.target is None:
            return 'idle'
        return 'nominal' if self.odom_fresh(t_s) else 'holding'

    def due(self, t_s: float, est_position=None, est_velocity=None
            ) -> tuple[float, float, float, float] | None:
        """The setpoint to send now, or None (no target, or landed: disarm).

        ``est_position`` (3,) m and ``est_velocity`` (3,) m/s are the vehicle's own estimate
        (world); without one the landing starts from the target and the failsafe's floor
        timer alone disarms (:meth:`~aerial_manipulator.sim.failsafe.MocapFailsafe.target`).
        """
        if self.target is None:
            return None
        x, y, z, yaw = self.target
        pos = None if est_position is None else tuple(est_position)
        vel = None if est_velocity is None else tuple(est_velocity)
        was_landing = self.failsafe.state == 'landing'
        xyz = self.failsafe.target(t_s, (x, y, z), pos, vel)
        self.landings += self.failsafe.state == 'landing' and not was_landing
        return None if xyz is None else (*xyz, yaw)


class VehicleClock:
    """Node-clock stamps (ns) for vehicle log timestamps (ms, 24-bit, wrapping).

    ``stamp = offset + φ + round((t_vehicle − φ) / period) · period``: the vehicle time is
    unwrapped and rounded to the log period on a grid whose phase φ is that of the first
    sample after :meth:`reset` (blocks sampled at one tick, whose timestamps differ by less
    than half a period, get one stamp: the offset is fixed by a tick's first sample), then
    shifted by the smallest (receive time − vehicle time) over the last ``window`` samples —
    the offset with the least link latency in it, robust to delayed packets and slow enough
    to follow clock drift. :meth:`reset` on every
    (re)connect (a rebooted vehicle restarts its clock; the blocks are re-phased).
    """

    WRAP_MS = 1 << 24

    def __init__(self, *, period_ms: int, window: int = 256) -> None:
        self.period_ms = int(period_ms)
        self._window = int(window)
        self.reset()

    def reset(self) -> None:
        self._offsets: list[int] = []
        self._last_raw: int | None = None
        self._wraps = 0
        self._phase_ms: int | None = None
        self._tick_stamps: dict[int, int] = {}

    def stamp_ns(self, vehicle_ms: int, receive_ns: int) -> int:
        raw = int(vehicle_ms) & (self.WRAP_MS - 1)
        if self._last_raw is not None and raw < self._last_raw - self.WRAP_MS // 2:
            self._wraps += 1
        self._last_raw = raw
        t_ms = raw + self._wraps * self.WRAP_MS
        if self._phase_ms is None:
            self._phase_ms = t_ms % self.period_ms
        phase = self._phase_ms
        tick_ns = (phase + round((t_ms - phase) / self.period_ms) * self.period_ms) * 1_000_000
        self._offsets = (self._offsets + [int(receive_ns) - t_ms * 1_000_000])[-self._window:]
        stamp = self._tick_stamps.get(tick_ns)
        if stamp is None:                           # the offset is fixed once per tick
            stamp = min(self._offsets) + tick_ns
            self._tick_stamps = {t: v for t, v in self._tick_stamps.items()
                                 if t > tick_ns - 8 * self.period_ms * 1_000_000}
            self._tick_stamps[tick_ns] = stamp
        return stamp


class ImuAssembler:
    """One ``imu`` sample per vehicle tick from its gyro, accelerometer and attitude parts.

    The parts are logged in different blocks (a block holds ≤ 26 bytes), and the firmware
    sends the blocks of one tick in an order that changes from tick to tick (its log timers
    are served in turn): publishing on the gyro with the latest attitude would pair the
    gyro of tick k with the attitude of tick k − 1 whenever the attitude's block comes
    second — a 10 ms older angle than rate in the state L1 and the feedforward use, in
    42 % of the samples of a SITL flight. So a sample is due once every part has
    arrived with the gyro's stamp (or a later one: a part whose block was sampled on the
    next tick does not hold the sample back), stamped as the gyro; a gyro whose sample is
    still incomplete when the next tick's gyro arrives is released with the parts
    at hand (counted in :attr:`held`). Stamps are :class:`VehicleClock`'s, ns.
    """

    PARTS = ('gyro', 'acc', 'quat')

    def __init__(self) -> None:
        self._latest: dict[str, tuple[int, np.ndarray]] = {}
        self._released = -1
        self.held = 0

    def add(self, part: str, stamp_ns: int, value) -> list[tuple[int, np.ndarray, np.ndarray,
                                                                 np.ndarray]]:
        """Take one part (``'gyro'`` rad/s, ``'acc'`` m/s², ``'quat'`` x, y, z, w) stamped
        ``stamp_ns``; the samples now due, as (stamp ns, quaternion, gyro, acc)."""
        if part not in self.PARTS:
            raise ConfigError(f'imu part must be one of {list(self.PARTS)}, got {part!r}')
        out = []
        gyro = self._latest.get('gyro')
        if part == 'gyro' and gyro is not None and self._released < gyro[0] < stamp_ns \
                and len(self._latest) == len(self.PARTS):
            self.held += 1                          # its tick's other parts never came
            out.append(self._release())
        self._latest[part] = (int(stamp_ns), np.asarray(value, dtype=float))
        gyro = self._latest.get('gyro')
        if (gyro is not None and gyro[0] > self._released and len(self._latest) == len(self.PARTS)
                and all(t >= gyro[0] for t, _ in self._latest.values())):
            out.append(self._release())
        return out

    def _release(self) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        stamp = self._latest['gyro'][0]
        self._released = stamp
        return stamp, self._latest['quat'][1], self._latest['gyro'][1], self._latest['acc'][1]


def vehicle_values(group: str, values) -> np.ndarray:
    """A log group's values in SI: gyro deg/s → rad/s, acc g → m/s²; others as logged."""
    v = np.asarray(values, dtype=float)
    if group == 'gyro':
        return np.radians(v)
    if group == 'acc':
        return v * G_M_S2
    return v
