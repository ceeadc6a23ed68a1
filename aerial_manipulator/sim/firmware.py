"""The onboard firmware model: estimator, baseline controllers, augmentation input, supervisor.

Loops (the Crazyflie's)
-----------------------
* 1 kHz (every IMU sample): Mahony attitude filter and CV Kalman prediction
  (:mod:`aerial_manipulator.sim.onboard`); each received Vicon pose corrects the Kalman filter.
* 500 Hz: the attitude controller. ``firmware.controller: pi`` runs
  :class:`~aerial_manipulator.control.pi_baseline.PIBaseline` (eq. 3.1) on the attitude
  reference of :class:`~aerial_manipulator.control.position.PositionPI`, which runs at 100 Hz
  (every 5th tick). ``geometric`` runs
  :class:`~aerial_manipulator.control.geometric.GeometricController` at 500 Hz instead.
* The augmentation torque (body frame, N·m), the sum of the last ``'ff'`` and ``'l1'`` inputs
  — each dropped to zero when older than ``firmware.augmentation_timeout_s`` — is added to
  the baseline moment before :meth:`~aerial_manipulator.model.mixing.Mixer.allocate`.

Supervisor (states in :data:`STATES`)
-------------------------------------
``disarmed`` at start (landed, motors off). ``arm(True)`` → ``idle`` (armed, motors still
off); the first setpoint → ``flying``. No setpoint for ``setpoint_timeout_s`` (0.5 s) →
``levelling``: attitude reference (0, 0, current yaw), PI attitude loop, thrust for a slow
descent at ``level_descent_rate_m_s``; for ``motors_off_timeout_s`` (2 s) → ``timeout``
(motors off; a new setpoint flies again). ``emergency_stop()`` → ``stopped`` (motors off,
latched until ``arm(True)``); ``arm(False)`` → ``disarmed``.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from aerial_manipulator.control.geometric import (GeometricController, GeometricSetpoint,
                                                  VehicleState)
from aerial_manipulator.control.pi_baseline import PIBaseline
from aerial_manipulator.control.position import PositionPI
from aerial_manipulator.model.mixing import Mixer
from aerial_manipulator.model.manipulator import GRAVITY_M_S2
from aerial_manipulator.model.rotation import matrix_to_euler_zyx, quat_to_matrix
from aerial_manipulator.sim.onboard import CVKalman, MahonyFilter

STATES = ('disarmed', 'idle', 'flying', 'levelling', 'timeout', 'stopped')
_MOTORS_ON = ('flying', 'levelling')


class Telemetry(NamedTuple):
    """Firmware log sample (what the Crazyflie's log blocks carry).

    stamp s; attitude (roll, pitch, yaw) rad and quaternion (x, y, z, w) — the onboard
    estimate; gyro rad/s and accel m/s², body frame (bias-affected, as measured);
    attitude_ref rad; moment (3,) N·m body frame, augmentation included; augmentation (3,) N·m
    (the sum in force) and feedforward (3,) N·m (its ``'ff'`` part);
    thrust_n N; rate_integral x_I1 (rad) and attitude_integral x_I2 (rad·s) per axis;
    position m and velocity m/s, world, onboard estimate; state (one of :data:`STATES`).
    """

    stamp: float
    attitude: tuple
    quaternion: tuple
    gyro: tuple
    accel: tuple
    attitude_ref: tuple
    moment: tuple
    augmentation: tuple
    feedforward: tuple
    thrust_n: float
    rate_integral: tuple
    attitude_integral: tuple
    position: tuple
    velocity: tuple
    state: str


class Firmware:
    """Onboard firmware (see the module doc). Times are sim time, s."""

    def __init__(self, vcfg, scfg) -> None:
        self.vcfg, self.fw = vcfg, scfg.firmware
        self.controller = self.fw.controller
        self.pi = PIBaseline.from_config(vcfg)
        self.position_loop = PositionPI.from_config(vcfg)
        self.geometric = None
        if self.controller == 'geometric':
            self.geometric = GeometricController.from_config(vcfg)
        self.mixer = Mixer.from_config(vcfg)
        self.mahony = MahonyFilter(self.fw.mahony_kp_1_s, self.fw.mahony_ki_1_s2)
        self.kalman = CVKalman(self.fw.kalman_accel_noise_m_s2, self.fw.kalman_position_noise_m)
        self.mass_kg = vcfg.total_mass_kg
        self.dt = 1.0 / vcfg.baseline_pi.rate_hz
        self._pos_every = max(1, round(vcfg.baseline_pi.rate_hz / vcfg.position_pi.rate_hz))
        self._kd_z = vcfg.position_pi.k_d_1_s[2]
        self.reset()

    # ------------------------------------------------------------ lifecycle
    def reset(self, *, position=(0.0, 0.0, 0.0), quaternion=(0.0, 0.0, 0.0, 1.0),
              arm_command=(0.0, 0.0)) -> None:
        """Power-on: disarmed, estimators at the given pose, controllers zeroed."""
        self.state = 'disarmed'
        self.mahony.reset(quaternion)
        self.kalman.reset(position)
        self._reset_controllers()
        self.gyro = (0.0, 0.0, 0.0)
        self.accel = (0.0, 0.0, GRAVITY_M_S2)
        self._setpoint = None
        self._setpoint_time = -math.inf
        self._aug = {'ff': ((0.0, 0.0, 0.0), -math.inf), 'l1': ((0.0, 0.0, 0.0), -math.inf)}
        self.arm_command = tuple(arm_command)
        self._arm_command_time = -math.inf
        self.ignored_arm_commands = 0
        self._tick = 0
        self._mocap_time = -math.inf
        self.attitude_ref = (0.0, 0.0, 0.0)
        self.moment = (0.0, 0.0, 0.0)
        self.augmentation = (0.0, 0.0, 0.0)
        self.feedforward = (0.0, 0.0, 0.0)
        self.thrust_n = 0.0
        self.u_sq = [0.0, 0.0, 0.0, 0.0]

    def _reset_controllers(self) -> None:
        self.pi.reset()
        self.position_loop.reset()
        if self.geometric is not None:
            self.geometric.reset()
        self._pos_out = (0.0, (0.0, 0.0, 0.0))

    def arm(self, on: bool) -> None:
        """Arm (→ ``idle``; the next setpoint → ``flying``) or disarm (→ ``disarmed``).
        Arming a vehicle whose motors are running (``flying``, ``levelling``) changes
        nothing, as the Crazyflie supervisor ignores a request for the state it is in: a
        ground station re-sending "arm" must not drop a flying vehicle to idle."""
        if on and self.state in _MOTORS_ON:
            return
        self.state = 'idle' if on else 'disarmed'

    def emergency_stop(self) -> None:
        """Motors off, latched until ``arm(True)``."""
        self.state = 'stopped'

    # --------------------------------------------------------------- inputs
    def receive_position_setpoint(self, time_s: float, position, yaw_rad: float) -> None:
        """Position (m, world) + yaw (rad) setpoint, as the commander's position mode."""
        self._setpoint = ('position', tuple(position), float(yaw_rad))
        self._on_setpoint(time_s)

    def receive_attitude_setpoint(self, time_s: float, attitude_rad, z_m: float) -> None:
        """Absolute roll/pitch/yaw (rad) with altitude hold at ``z_m`` (commander zDistance mode)."""
        self._setpoint = ('attitude', tuple(attitude_rad), float(z_m))
        self._on_setpoint(time_s)

    def _on_setpoint(self, time_s: float) -> None:
        self._setpoint_time = time_s
        if self.state in ('idle', 'levelling', 'timeout'):
            if self.state != 'levelling':
                self._reset_controllers()
            self.state = 'flying'

    def receive_augmentation(self, time_s: float, torque_nm, source: str) -> None:
        """Augmentation torque (3,) N·m, body frame, from ``source`` 'ff' or 'l1'."""
        self._aug[source] = ((float(torque_nm[0]), float(torque_nm[1]), float(torque_nm[2])),
                             time_s)

    def receive_arm_command(self, time_s: float, angles) -> None:
        """Servo commands (2,), rad, body-relative; ignored while disarmed or stopped (the
        vehicle app moves the arm only once the supervisor has armed the vehicle)."""
        if self.state in ('disarmed', 'stopped'):
            self.ignored_arm_commands += 1
            return
        self.arm_command = (float(angles[0]), float(angles[1]))
        self._arm_command_time = time_s

    def on_imu(self, sample, dt: float) -> None:
        """1 kHz: attitude filter and Kalman prediction from one IMU sample."""
        self.gyro, self.accel = sample.gyro, sample.accel
        self.mahony.update(sample.gyro, sample.accel, dt)
        ax, ay, az = self.mahony.rotate_to_world(sample.accel)
        self.kalman.predict((ax, ay, az - GRAVITY_M_S2), dt)

    def on_mocap(self, time_s: float, pose) -> None:
        """A received Vicon pose corrects the position filter and aids the attitude filter."""
        self.kalman.correct(pose.position)
        gain = self.fw.mocap_attitude_gain_1_s
        if gain > 0.0:
            dt = min(time_s - self._mocap_time, 0.1)
            if dt > 0.0:
                self.mahony.correct_attitude(pose.quaternion, gain * dt)
        self._mocap_time = time_s

    # --------------------------------------------------------------- control
    def motors_on(self) -> bool:
        """True in the states that spin the motors."""
        return self.state in _MOTORS_ON

    def servo_command(self, time_s: float):
        """Servo commands in force (the last received, held for ``arm_command_timeout_s``)."""
        if time_s - self._arm_command_time > self.fw.arm_command_timeout_s:
            return (0.0, 0.0)
        return self.arm_command

    def control(self, time_s: float) -> list:
        """One 500 Hz tick: supervisor, controllers, augmentation, mixing → u_sq (4,) rad²/s²."""
        self._supervise(time_s)
        self._tick += 1
        if not self.motors_on():
            self._reset_controllers()
            self.moment, self.thrust_n = (0.0, 0.0, 0.0), 0.0
            self.augmentation = self.feedforward = (0.0, 0.0, 0.0)
            self.u_sq = [0.0, 0.0, 0.0, 0.0]
            return self.u_sq
        self.augmentation = self._augmentation(time_s)
        self._law(self.augmentation)
        return self.u_sq

    def _law(self, aug) -> None:
        """The control law of one flying tick: baseline + ``aug`` (3,) N·m → mixer; sets
        ``attitude_ref``, ``moment``, ``thrust_n`` and ``u_sq``."""
        att = self.mahony.euler()
        if self.state == 'levelling':
            thrust, mom = self._level(att)
        elif self.controller == 'geometric' and self._setpoint[0] == 'position':
            thrust, mom = self._geometric(att)
        else:
            thrust, mom = self._cascade(att)
        mx, my, mz = mom[0] + aug[0], mom[1] + aug[1], mom[2] + aug[2]
        self.moment = (mx, my, mz)
        u, achieved = self.mixer.allocate_unchecked(thrust, mx, my, mz)
        self.thrust_n = achieved[0]
        self.u_sq = u

    def _supervise(self, time_s: float) -> None:
        if self.state not in _MOTORS_ON:
            return
        age = time_s - self._setpoint_time
        if age > self.fw.motors_off_timeout_s:
            self.state = 'timeout'
        elif age > self.fw.setpoint_timeout_s:
            self.state = 'levelling'

    def _augmentation(self, time_s: float) -> tuple:
        tx = ty = tz = 0.0
        limit = self.fw.augmentation_timeout_s
        self.feedforward = (0.0, 0.0, 0.0)
        for source, (torque, t) in self._aug.items():
            if time_s - t <= limit:
                tx, ty, tz = tx + torque[0], ty + torque[1], tz + torque[2]
                if source == 'ff':
                    self.feedforward = torque
        return tx, ty, tz

    def _cascade(self, att) -> tuple:
        kind, a, b = self._setpoint
        pos, vel = self.kalman.p, self.kalman.v
        if (self._tick - 1) % self._pos_every == 0:
            dt_pos = self._pos_every * self.dt
            if kind == 'position':
                thrust, ref = self.position_loop.update_unchecked(a, pos, vel, b, att[2], dt_pos)
            else:
                thrust, _ = self.position_loop.update_unchecked((pos[0], pos[1], b), pos, vel,
                                                                a[2], att[2], dt_pos)
                ref = a
            self._pos_out = (float(thrust), tuple(float(r) for r in ref))
        thrust, ref = self._pos_out
        self.attitude_ref = ref
        return thrust, self.pi.update_unchecked(ref, att, self.gyro, self.dt)

    def _level(self, att) -> tuple:
        ref = (0.0, 0.0, att[2])
        self.attitude_ref = ref
        vz = self.kalman.v[2]
        tilt = max(0.5, math.cos(att[0]) * math.cos(att[1]))
        thrust = self.mass_kg * (GRAVITY_M_S2 + self._kd_z * (-self.fw.level_descent_rate_m_s - vz))
        return max(0.0, thrust / tilt), self.pi.update_unchecked(ref, att, self.gyro, self.dt)

    def _geometric(self, att) -> tuple:
        _, sp_pos, sp_yaw = self._setpoint
        z3 = np.zeros(3)
        sp = GeometricSetpoint(np.array(sp_pos), z3, z3, sp_yaw)
        state = VehicleState(np.array(self.kalman.p), np.array(self.kalman.v),
                             quat_to_matrix(self.mahony.quaternion), np.array(self.gyro))
        thrust, moment = self.geometric.update(sp, state)
        self.attitude_ref = matrix_to_euler_zyx(self.geometric.R_d)
        return thrust, moment.tolist()

    # ------------------------------------------------------------- telemetry
    def integrators(self) -> tuple[tuple, tuple]:
        """(x_I1 rad, x_I2 rad·s) per axis of the attitude cascade, eq. 3.1."""
        return tuple(self.pi.rate_integral.tolist()), tuple(self.pi.attitude_integral.tolist())

    def telemetry(self, time_s: float) -> Telemetry:
        """The current log sample."""
        return Telemetry(time_s, self.mahony.euler(), self.mahony.quaternion, tuple(self.gyro),
                         tuple(self.accel), tuple(self.attitude_ref), tuple(self.moment),
                         tuple(self.augmentation), tuple(self.feedforward), self.thrust_n,
                         *self.integrators(),
                         tuple(self.kalman.p), tuple(self.kalman.v), self.state)
