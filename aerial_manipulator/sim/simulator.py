"""The simulated vehicle in one object: MuJoCo plant, onboard firmware, sensors and radio link.

Usable headless (scenarios, tests) and from a ROS node in lockstep (``sim_node``): the caller
owns the clock, pushes commands in, calls :meth:`Simulator.step`, and publishes what comes out.

API
---
``sim = Simulator(vehicle_cfg, sim_cfg, seed=0, payload_kg=0.0, firmware_impl='python')``
(``firmware_impl='c'``: the vehicle app's compiled C law, :mod:`.firmware_c`; the whole
vehicle loop compiled, many steps per call: :class:`~.compiled.CompiledSimulator`)
    Builds everything; starts landed and disarmed at the origin (``reset()``).
``sim.reset(*, airborne=False, position=(0, 0, 1), arm_angles=(0, 0))``
    Landed, or ``airborne=True``: hovering at ``position``, armed with that position setpoint,
    rotors at hover speed, estimators on the truth — for short scenarios that skip take-off.
``sim.arm(on)``, ``sim.emergency_stop()``
    The ``arm`` / ``emergency_stop`` services (immediate).
``sim.set_position_setpoint(pos (3,), yaw, stamp)``; ``sim.set_attitude_setpoint(rpy (3,), z,
stamp)``; ``sim.set_arm_command(angles (2,), stamp)``; ``sim.set_augmentation(torque (3,),
stamp, source='ff'|'l1')``
    Commands over the radio: delivered to the firmware ``radio.latency_s`` after the call.
    ``stamp`` (s) is the sample time the command was computed from (kept for latency
    accounting); the supervisor and augmentation timeouts run on delivery time.
``sim.set_payload(kg)``
    Physical tip payload (pick-up / release), unknown to the firmware.
``out = sim.step(n=1)``
    Advances n × ``physics.timestep_s``; returns a :class:`StepOutput` of what became due:
    ``imu`` (1 kHz :class:`~.sensors.ImuSample`, at the vehicle, no link latency — the
    in-process graph's input), ``mocap`` (Vicon poses after their latency), ``logs``
    (:class:`~.firmware.Telemetry` at ``radio.log_rate_hz``, after the radio latency).
``sim.time_s``, ``sim.ground_truth()`` (:class:`GroundTruth`), ``sim.firmware``
    (``.telemetry(t)``, ``.state``), ``sim.plant`` (MuJoCo ``model``/``data``;
    ``.diverged`` turns True if MuJoCo ever met a NaN/huge acceleration, e.g. in a crash).

Determinism: all noise comes from ``numpy.random.default_rng(seed)`` (split into independent
streams per sensor), so the same seed and commands give the identical trajectory.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from aerial_manipulator.checks import finite_array, finite_scalar
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import GRAVITY_M_S2
from aerial_manipulator.sim.firmware_c import make_firmware
from aerial_manipulator.sim.physics import Plant
from aerial_manipulator.sim.sensors import DelayLine, Imu, Mocap


def _finite_floats(name: str, value, n: int) -> tuple:
    """``value`` as a tuple of ``n`` finite Python floats, or InputError naming ``name``.

    The commands' boundary check (called at up to 500 Hz): the same contract as
    :func:`~aerial_manipulator.checks.finite_array` for a flat vector, without numpy's
    per-call overhead."""
    try:
        out = tuple(map(float, value))
    except (TypeError, ValueError) as exc:
        raise InputError(f'{name} must be {n} real numbers, got {value!r}') from exc
    if len(out) != n or getattr(value, 'ndim', 1) != 1:
        raise InputError(f'{name} must have shape ({n},), got {value!r}')
    for v in out:
        if not math.isfinite(v):
            raise InputError(f'{name} must be finite, got {list(out)}')
    return out


class GroundTruth(NamedTuple):
    """True state: stamp s; position m and velocity m/s (world, base_link origin); quaternion
    (x, y, z, w) body→world; body_rates rad/s (body); arm angles/rates body-relative (rad,
    rad/s: link 1, link 2) and inertial (body-relative + pitch)."""

    stamp: float
    position: tuple
    velocity: tuple
    quaternion: tuple
    body_rates: tuple
    arm_angles: tuple
    arm_rates: tuple
    arm_angles_inertial: tuple
    arm_rates_inertial: tuple


class StepOutput(NamedTuple):
    """Samples that became due during one :meth:`Simulator.step` call, oldest first."""

    imu: list
    mocap: list
    logs: list


class Simulator:
    """See the module docstring for the API."""

    def __init__(self, vehicle_cfg, sim_cfg, *, seed: int = 0, payload_kg: float = 0.0,
                 firmware_impl: str = 'python') -> None:
        self.vcfg, self.scfg = vehicle_cfg, sim_cfg
        self.seed = int(seed)
        self.plant = Plant(vehicle_cfg, sim_cfg, payload_kg=payload_kg)
        self.firmware = make_firmware(vehicle_cfg, sim_cfg, firmware_impl)
        self.dt = self.plant.dt
        self._imu_every = round(1.0 / (sim_cfg.imu.rate_hz * self.dt))
        self._ctrl_every = max(1, round(1.0 / (vehicle_cfg.baseline_pi.rate_hz * self.dt)))
        self._log_every = max(1, round(1.0 / (sim_cfg.radio.log_rate_hz * self.dt)))
        self._sensordata = self.plant.data.sensordata   # a live view (stable with the data)
        self.reset()

    # ------------------------------------------------------------ lifecycle
    def reset(self, *, airborne: bool = False, position=(0.0, 0.0, 1.0),
              arm_angles=(0.0, 0.0), yaw_rad: float = 0.0) -> None:
        """Restart (fresh noise streams from the seed). Landed & disarmed, or hovering."""
        seqs = np.random.SeedSequence(self.seed).spawn(2)
        self.imu = Imu(self.scfg.imu, np.random.default_rng(seqs[0]))
        self.mocap = Mocap(self.scfg.mocap, np.random.default_rng(seqs[1]))
        self._uplink = DelayLine(self.scfg.radio.latency_s)
        self._downlink = DelayLine(self.scfg.radio.latency_s)
        p = finite_array('position', position, (3,))
        a = finite_array('arm_angles', arm_angles, (2,))
        self._step_count = 0
        start = (p[0], p[1], p[2] if airborne else None)
        self.plant.reset(position=start, yaw_rad=yaw_rad, arm_angles=a)
        truth = self.ground_truth()
        self.firmware.reset(position=truth.position, quaternion=truth.quaternion,
                            arm_command=tuple(a))
        self.firmware.receive_arm_command(0.0, a)
        self.plant.set_servo_commands(a)
        if airborne:
            self.firmware.arm(True)
            self.firmware.receive_position_setpoint(0.0, p, yaw_rad)
            self._spin_up_hover()

    def _spin_up_hover(self) -> None:
        w = math.sqrt(self.vcfg.total_mass_kg * GRAVITY_M_S2 / 4.0
                      / self.vcfg.quadrotor.thrust_coefficient_n_per_rad2_s2)
        self.plant.rotor_speed[:] = [w] * 4
        self.plant.set_rotor_commands([w * w] * 4)

    # ------------------------------------------------------------- commands
    def arm(self, on: bool) -> None:
        """Arm / disarm the vehicle (the ``arm`` service)."""
        self.firmware.arm(bool(on))

    def emergency_stop(self) -> None:
        """Motors off at once (the ``emergency_stop`` service)."""
        self.firmware.emergency_stop()

    def set_position_setpoint(self, position, yaw_rad: float, stamp: float) -> None:
        """Position (m, world) and yaw (rad) setpoint, over the radio."""
        p = _finite_floats('position', position, 3)
        y = finite_scalar('yaw_rad', yaw_rad)
        self._uplink.put(self.time_s, ('position', p, y, finite_scalar('stamp', stamp)))

    def set_attitude_setpoint(self, attitude_rad, z_m: float, stamp: float) -> None:
        """Absolute (roll, pitch, yaw) rad with altitude hold at ``z_m`` m, over the radio."""
        a = _finite_floats('attitude_rad', attitude_rad, 3)
        self._uplink.put(self.time_s, ('attitude', a, finite_scalar('z_m', z_m),
                                       finite_scalar('stamp', stamp)))

    def set_arm_command(self, angles, stamp: float) -> None:
        """Servo commands (2,), rad, body-relative, over the radio (app channel)."""
        a = _finite_floats('angles', angles, 2)
        self._uplink.put(self.time_s, ('arm', a, None, finite_scalar('stamp', stamp)))

    def set_augmentation(self, torque_nm, stamp: float, source: str = 'ff') -> None:
        """Augmentation torque (3,), N·m, body frame, from ``source`` 'ff' or 'l1'."""
        if source not in ('ff', 'l1'):
            raise InputError(f"source must be 'ff' or 'l1', got {source!r}")
        t = _finite_floats('torque_nm', torque_nm, 3)
        self._uplink.put(self.time_s, ('aug', t, source, finite_scalar('stamp', stamp)))

    def set_payload(self, payload_kg: float) -> None:
        """The physical tip payload, kg (unknown to the firmware)."""
        self.plant.set_payload(payload_kg)

    def _deliver(self, t: float) -> None:
        fw = self.firmware
        for kind, a, b, _stamp in self._uplink.pop_due(t):
            if kind == 'position':
                fw.receive_position_setpoint(t, a, b)
            elif kind == 'attitude':
                fw.receive_attitude_setpoint(t, a, b)
            elif kind == 'arm':
                fw.receive_arm_command(t, a)
            else:
                fw.receive_augmentation(t, a, b)

    # ------------------------------------------------------------------ step
    @property
    def time_s(self) -> float:
        """Simulation time, s."""
        return self.plant.data.time

    def step(self, n: int = 1) -> StepOutput:
        """Advance ``n`` physics steps (see the module doc for what is returned)."""
        out = StepOutput([], [], [])
        plant, fw, imu, mocap = self.plant, self.firmware, self.imu, self.mocap
        data, sensordata = plant.data, self._sensordata
        uplink, downlink, poses = self._uplink, self._downlink, mocap.out
        imu_every, ctrl_every, log_every = self._imu_every, self._ctrl_every, self._log_every
        k = self._step_count
        for _ in range(int(n)):
            t = data.time
            t_due = t + 1e-9   # DelayLine.pop_due's tolerance: physics-grid times are exact
            if uplink.next_s <= t_due:
                self._deliver(t)
            if poses.next_s <= t_due:
                for pose in poses.pop_due(t):
                    fw.on_mocap(t, pose)
                    out.mocap.append(pose)
            if k % imu_every == 0:
                s = imu.sample(t, sensordata)
                fw.on_imu(s, imu.period_s)
                out.imu.append(s)
            if k % ctrl_every == 0:
                plant.set_rotor_commands(fw.control(t), motors_on=fw.motors_on())
                plant.set_servo_commands(fw.servo_command(t))
            if k % log_every == 0:
                downlink.put(t, fw.telemetry(t))
            if downlink.next_s <= t_due:
                out.logs.extend(downlink.pop_due(t))
            plant.step()
            k += 1
            self._step_count = k
            if data.time + 1e-9 >= mocap.next_capture_s:
                self._capture_mocap(data)
        return out

    def step_external(self, u_sq, *, motors_on: bool) -> StepOutput:
        """One physics step flown by a firmware outside this object (the SITL firmware):
        the IMU sample of the step's start (``imu``, one), then the plant advanced under the
        squared rotor speed commands ``u_sq`` (4,), rad²/s² (M1..M4, through the motor lag),
        the servos holding their command; Vicon poses that became due in ``mocap``. The
        onboard model (``self.firmware``) and the radio model are not used."""
        plant, data = self.plant, self.plant.data
        t = data.time
        out = StepOutput([self.imu.sample(t, self._sensordata)], [], [])
        if self.mocap.out.next_s <= t + 1e-9:
            out.mocap.extend(self.mocap.out.pop_due(t))
        plant.set_rotor_commands(u_sq, motors_on=motors_on)
        plant.step()
        self._step_count += 1
        if data.time + 1e-9 >= self.mocap.next_capture_s:
            self._capture_mocap(data)
        return out

    def _capture_mocap(self, data) -> None:
        x, y, z, qw, qx, qy, qz = data.qpos[0:7].tolist()
        self.mocap.capture(data.time, (x, y, z), (qx, qy, qz, qw))

    # ---------------------------------------------------------------- truth
    def ground_truth(self) -> GroundTruth:
        """The true state now (see :class:`GroundTruth`)."""
        d = self.plant.data
        q, v = d.qpos, d.qvel
        quat = (float(q[4]), float(q[5]), float(q[6]), float(q[3]))
        x, y, z, w = quat
        pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
        # pitch rate θ̇ from body rates: θ̇ = q cos φ − r sin φ
        roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch_rate = float(v[4]) * math.cos(roll) - float(v[5]) * math.sin(roll)
        ab, rb = self.plant.joint_angles(), self.plant.joint_rates()
        ab, rb = (float(ab[0]), float(ab[1])), (float(rb[0]), float(rb[1]))
        return GroundTruth(d.time, (float(q[0]), float(q[1]), float(q[2])),
                           (float(v[0]), float(v[1]), float(v[2])), quat,
                           (float(v[3]), float(v[4]), float(v[5])), ab, rb,
                           (ab[0] + pitch, ab[1] + pitch),
                           (rb[0] + pitch_rate, rb[1] + pitch_rate))
