"""Offline re-run: feed a recorded flight through the estimator, feedforward and L1 cores.

The bag's vehicle topics (``imu``, ``control/moment``, ``control/feedforward``,
``arm/command``, ``control/attitude_reference``, ``control/rate_integral``,
``control/attitude_integral``, under an optional namespace) are deserialised with rclpy and
converted by the very functions the live nodes use (:mod:`aerial_manipulator.runtime.convert`),
then run, faster than real time, through the ROS-free cores in the order and with the
matching rules of ``accel_estimator_node``, ``feedforward_node`` and ``l1_node``:

- angular acceleration, per imu sample t (stamp order): the ``control/moment`` stamped t
  (``moment_match='same'``, the node's default; ``'before'``: the latest stamped before t),
  minus the feedforward inside it — ``control/feedforward_applied`` stamped like the moment
  where the vehicle recorded it (else the latest applied one at most ``HELD_APPLIED_S``
  older; ``estimation.angular_acceleration.total_moment``), or, in a bag without it, the
  latest ``control/feedforward`` stamped before that moment (û_c = u_m − u_ff, see
  ``accel_estimator_node``); a gap > ``max_gap_s`` resets the filter at the gyro and
  outputs zero. The backward difference of the gyro is computed alongside
  (thesis figs. 3.3/3.4).
- feedforward, per imu sample t: the latest ``arm/command`` received before the sample (bag
  time order), clipped to the joint limits; pitch from the imu attitude (ZYX), q from the
  gyro, θ̈ from the re-run estimate stamped t; u_ff clamped to twice the servo torque limit.
- L1, per imu sample t: reference and integrators stamped t (else the last one before,
  held); none yet → zero output and a predictor restart.

With a bag recorded from the live nodes and the same vehicle config, the outputs equal the
recorded ones (the test checks all three against the live nodes, to 1e-12). With changed
gains (``cfg`` built with overrides) they show what the new settings would have done on that
flight, open loop: the recorded vehicle did not react to them.
"""
from __future__ import annotations

import os
from bisect import bisect_left, bisect_right
from dataclasses import dataclass, field

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

from aerial_manipulator.bag.reader import cdr_trim, full_name, open_bag
from aerial_manipulator.bag.record import message_class
from aerial_manipulator.bag.storage import BagWriter
from aerial_manipulator.control.feedforward import TorqueFeedforward
from aerial_manipulator.control.l1 import L1Augmentation
from aerial_manipulator.errors import AerialManipulatorError, ConfigError
from aerial_manipulator.estimation.angular_acceleration import (
    AngularAccelerationFilter, BackwardDifference, total_moment)
from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.runtime import convert

IMU, MOMENT, FEEDFORWARD = 'imu', 'control/moment', 'control/feedforward'
APPLIED = 'control/feedforward_applied'
COMMAND, REFERENCE = 'arm/command', 'control/attitude_reference'
RATE_INT, ATT_INT = 'control/rate_integral', 'control/attitude_integral'
INPUTS = (IMU, MOMENT, FEEDFORWARD, APPLIED, COMMAND, REFERENCE, RATE_INT, ATT_INT)
#: Output topic → message kind ('accel' = AccelStamped angular, 'wrench' = WrenchStamped
#: torque); the feedforward and L1 topics have the live nodes' names.
OUTPUTS = {'angular_acceleration': 'accel',
           'angular_acceleration/backward_difference': 'accel',
           'control/feedforward': 'wrench', 'control/l1': 'wrench',
           'l1/disturbance': 'wrench'}


@dataclass(frozen=True)
class RerunOptions:
    """The live nodes' own parameters (their defaults; DESIGN.md: augmentation included)."""

    moment_includes_augmentation: bool = True
    moment_match: str = 'same'               # 'same' stamp as the imu sample, or 'before'
    feedforward_mode: str | None = None      # None: the vehicle config's feedforward.mode
    payload_kg: float | None = None          # None: manipulator.modelled_payload_kg
    max_gap_s: float = 0.5


@dataclass
class Inputs:
    """Recorded samples per input topic, converted: (stamp_ns, bag_ns, value), stamp order."""

    samples: dict[str, list[tuple[int, int, object]]] = field(default_factory=dict)
    rejected: int = 0
    _stamps: dict[str, list[int]] = field(default_factory=dict, repr=False)

    def stamps(self, topic: str) -> list[int]:
        """Stamps of ``topic`` in order (cached: call after loading)."""
        if topic not in self._stamps:
            self._stamps[topic] = [s[0] for s in self.samples.get(topic, [])]
        return self._stamps[topic]


_CONVERT = {
    IMU: lambda m: convert.imu_from_msg(m),
    MOMENT: lambda m: convert.wrench_from_msg(m),
    FEEDFORWARD: lambda m: convert.wrench_from_msg(m),
    APPLIED: lambda m: convert.wrench_from_msg(m),
    COMMAND: lambda m: convert.joint_state_from_msg(m),
    REFERENCE: lambda m: convert.vector3_from_msg(m, limit=convert.LIMITS.angle_rad,
                                                  name=REFERENCE),
    RATE_INT: lambda m: convert.vector3_from_msg(m, limit=convert.LIMITS.integrator,
                                                 name=RATE_INT),
    ATT_INT: lambda m: convert.vector3_from_msg(m, limit=convert.LIMITS.integrator,
                                                name=ATT_INT),
}


def load_inputs(path: str | os.PathLike, *, namespace: str = '') -> Inputs:
    """Read the input topics of the bag at ``path``; drop what a live node would reject."""
    names = {full_name(t, namespace): t for t in INPUTS}
    out = Inputs({t: [] for t in INPUTS})
    guards = {t: convert.StampGuard() for t in INPUTS}
    with open_bag(path) as reader:
        conns = [c for c in reader.connections if c.topic in names]
        classes = {c.topic: message_class(c.msgtype) for c in conns}
        if not conns:   # rosbags reads every connection when given none
            return out
        for conn, bag_ns, data in reader.messages(connections=conns):
            topic = names[conn.topic]
            try:
                value = _CONVERT[topic](deserialize_message(data, classes[conn.topic]))
                guards[topic].check(value.stamp_ns, 0)
            except AerialManipulatorError:
                out.rejected += 1
                continue
            out.samples[topic].append((value.stamp_ns, bag_ns, value))
    return out


def _last_before(stamps: list[int], t: int, *, inclusive: bool = False) -> int | None:
    i = (bisect_right if inclusive else bisect_left)(stamps, t)
    return i - 1 if i > 0 else None


class Rerun:
    """The three live pipelines over one recorded flight (see the module docstring)."""

    def __init__(self, cfg, options: RerunOptions = RerunOptions()) -> None:
        if options.moment_match not in ('same', 'before'):
            raise ConfigError(f"moment_match must be 'same' or 'before', "
                              f'got {options.moment_match!r}')
        self.cfg, self.options = cfg, options
        self.filter = AngularAccelerationFilter.from_config(cfg)
        self.backward = BackwardDifference()
        mode = options.feedforward_mode or cfg.feedforward.mode
        payload = (cfg.manipulator.modelled_payload_kg if options.payload_kg is None
                   else options.payload_kg)
        self.ff = TorqueFeedforward(cfg, mode=mode, payload_kg=payload)
        self.l1 = L1Augmentation.from_config(cfg)
        m = cfg.manipulator
        self._limits = np.array([m.joint1_limits_rad, m.joint2_limits_rad])
        self._torque_bound = 2.0 * cfg.servo.torque_limit_nm

    def run(self, inputs: Inputs) -> dict[str, list[tuple[int, np.ndarray]]]:
        """Outputs per topic of :data:`OUTPUTS`: ``[(stamp_ns, (3,) vector), ...]``."""
        accel = self._accel(inputs)
        out = {'angular_acceleration': accel[0],
               'angular_acceleration/backward_difference': accel[1]}
        out['control/feedforward'] = self._feedforward(inputs, dict(accel[0]))
        out['control/l1'], out['l1/disturbance'] = self._l1(inputs)
        return out

    def _total_moment(self, inputs: Inputs, t: int) -> np.ndarray:
        ms, fs = inputs.stamps(MOMENT), inputs.stamps(FEEDFORWARD)
        if self.options.moment_match == 'same':
            i = _last_before(ms, t, inclusive=True)
            i = i if i is not None and ms[i] == t else None
        else:
            i = _last_before(ms, t)
        if i is None:
            return np.zeros(3)
        m_stamp, _, m = inputs.samples[MOMENT][i]
        if not self.options.moment_includes_augmentation:
            return m.torque
        applied = inputs.stamps(APPLIED)
        k = _last_before(applied, m_stamp, inclusive=True)
        if k is not None and applied[k] == m_stamp:
            return total_moment(m.torque, applied=inputs.samples[APPLIED][k][2].torque)[0]
        ff = held = None
        if not applied:   # the node reads control/feedforward only without an applied one
            j = _last_before(fs, m_stamp)
            ff = None if j is None else inputs.samples[FEEDFORWARD][j][2].torque
        elif k is not None:
            held = ((m_stamp - applied[k]) * 1e-9, inputs.samples[APPLIED][k][2].torque)
        return total_moment(m.torque, feedforward=ff, held_applied=held)[0]

    def _accel(self, inputs: Inputs):
        est_out, bd_out, last = [], [], None
        for t, _, imu in inputs.samples[IMU]:
            moment = self._total_moment(inputs, t)
            if last is None or (t - last) * 1e-9 > self.options.max_gap_s:
                self.filter.reset(imu.gyro)
                self.backward.reset(imu.gyro)
                est, bd = np.zeros(3), np.zeros(3)
            else:
                dt = (t - last) * 1e-9
                est = self.filter.update(imu.gyro, moment, dt)
                bd = self.backward.update(imu.gyro, dt)
            last = t
            est_out.append((t, np.array(est, dtype=float)))
            bd_out.append((t, bd))
        return est_out, bd_out

    def _feedforward(self, inputs: Inputs, accel: dict[int, np.ndarray]):
        commands = sorted(inputs.samples[COMMAND], key=lambda s: s[1])
        command_bag = [c[1] for c in commands]
        out, last = [], None
        for t, bag_ns, imu in inputs.samples[IMU]:
            k = _last_before(command_bag, bag_ns, inclusive=True)
            command = np.zeros(2) if k is None else commands[k][2].position
            command = np.clip(command, self._limits[:, 0], self._limits[:, 1])
            pitch_accel = float(accel[t][1]) if t in accel else 0.0
            _, pitch, _ = quat_to_euler_zyx(imu.quaternion)
            gap = None if last is None else (t - last) * 1e-9
            if gap is None or gap > self.options.max_gap_s:
                self.ff.reset(command)
                gap = 1e-3
            last = t
            res = self.ff.update(command, pitch, float(imu.gyro[1]), pitch_accel, gap)
            u_ff = min(max(res.torque_nm, -self._torque_bound), self._torque_bound)
            out.append((t, np.array([0.0, u_ff, 0.0])))
        return out

    def _held(self, inputs: Inputs, topic: str, t: int):
        i = _last_before(inputs.stamps(topic), t, inclusive=True)
        return None if i is None else inputs.samples[topic][i][2].vector

    def _l1(self, inputs: Inputs):
        u_out, sigma_out, last = [], [], None
        for t, _, imu in inputs.samples[IMU]:
            values = {k: self._held(inputs, k, t) for k in (REFERENCE, RATE_INT, ATT_INT)}
            if any(v is None for v in values.values()):
                last = None
                u_out.append((t, np.zeros(3)))
                sigma_out.append((t, np.zeros(3)))
                continue
            gap = None if last is None else (t - last) * 1e-9
            if gap is None or gap > self.options.max_gap_s:
                self.l1.reset()
                gap = self.cfg.l1.adaptation_period_s
            last = t
            angles = np.array(quat_to_euler_zyx(imu.quaternion))
            states = np.column_stack([angles, imu.gyro, values[RATE_INT], values[ATT_INT]])
            u_out.append((t, np.array(self.l1.update(states, values[REFERENCE], gap))))
            sigma_out.append((t, np.array(self.l1.disturbance_torque_nm)))
        return u_out, sigma_out


def _message(kind: str, stamp_ns: int, vector: np.ndarray):
    if kind == 'accel':
        return convert.angular_accel_msg(stamp_ns, vector)
    return convert.wrench_msg(stamp_ns, np.zeros(3), vector)


def write_bag(outputs: dict, path: str | os.PathLike, *, namespace: str = '',
              storage: str = 'mcap') -> dict:
    """Write ``outputs`` as a new bag (bag time = header stamp); return its metadata."""
    types = {'accel': 'geometry_msgs/msg/AccelStamped',
             'wrench': 'geometry_msgs/msg/WrenchStamped'}
    rows = sorted((t, topic, v) for topic, samples in outputs.items() for t, v in samples)
    writer = BagWriter(path, storage=storage)
    writer.open()
    conns = {topic: writer.add_topic(full_name(topic, namespace), types[OUTPUTS[topic]])
             for topic in outputs}
    for t, topic, v in rows:
        kind = OUTPUTS[topic]
        data = cdr_trim(serialize_message(_message(kind, t, v)), types[kind])
        writer.write(conns[topic], t, data)
    return writer.close()


def write_csv(outputs: dict, path: str | os.PathLike) -> int:
    """One row per output sample: ``stamp_ns,topic,x,y,z``; return the row count."""
    rows = sorted((t, topic, v) for topic, samples in outputs.items() for t, v in samples)
    with open(path, 'x', encoding='utf8') as fh:
        fh.write('stamp_ns,topic,x,y,z\n')
        for t, topic, v in rows:
            x, y, z = (float(c) for c in v)
            fh.write(f'{t},{topic},{x!r},{y!r},{z!r}\n')
    return len(rows)
