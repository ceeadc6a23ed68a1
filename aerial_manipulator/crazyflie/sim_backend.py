"""The simulator as the vehicle behind a virtual Crazyflie (a :class:`VehicleBackend`).

Binds :class:`~aerial_manipulator.sim.simulator.Simulator` to the CRTP services:

* ``advance(t)`` steps the physics (1 kHz) up to ``t``; the virtual Crazyflie calls it in real
  time (or scaled, or lockstep). Vicon poses and ground truth that became due are handed to
  ``on_mocap`` / ``on_truth`` callbacks (the ROS node publishes them as the room would).
* The room's Vicon reaches the onboard estimator **only as extpose** (the bridge's job), so
  the simulator's own Vicon → firmware path is cut here; extpose/extpos packets go to the
  firmware's pose correction instead.
* Position setpoints → the firmware's commander; 'stop' and a zero-thrust legacy setpoint
  stop the motors (as the real commander does; the thrust-lock release is such a setpoint
  and is harmless on the ground); arming and emergency stop → the supervisor.
* App-channel packets → :class:`~aerial_manipulator.crazyflie.vehicle_app.
  AugmentationReceiver` (seq, timeout ``amapp.timeoutMs``, ack) → augmentation torque and
  servo commands into the simulated firmware.
* Log variables: :data:`aerial_manipulator.crazyflie.log_plan` names, in the firmware's
  wire units (gyro deg/s, acc g), read from the firmware's telemetry at the block's time;
  ``amapp.s1Us/s2Us`` the pulses the app drives (the centre pulse until a servo command).

Uplink commands pass through the simulator's radio model (``radio.latency_s``); log reads are
the telemetry at send time (the UDP socket is the downlink). Times in s of sim time.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from aerial_manipulator.crazyflie.appchannel_packet import VERSION
from aerial_manipulator.crazyflie.backend import LogVariable, ParamVariable, Setpoint
from aerial_manipulator.crazyflie.log_plan import FAST_GROUPS, SERVO_GROUPS, SLOW_GROUPS
from aerial_manipulator.crazyflie.protocol import SupervisorBit
from aerial_manipulator.crazyflie.vehicle_app import AugmentationReceiver, servo_pulse_us
from aerial_manipulator.crazyflie.vehicle_app_c import CAugmentationReceiver
from aerial_manipulator.model.manipulator import GRAVITY_M_S2
from aerial_manipulator.firmware_app.claw import servo_pulse_us as servo_pulse_us_c
from aerial_manipulator.sim.firmware_c import CFirmware
from aerial_manipulator.sim.sensors import MocapPose

_EXTRA_LOGS = (('stateEstimate', 'x'), ('stateEstimate', 'y'), ('stateEstimate', 'z'),
               ('stateEstimate', 'vx'), ('stateEstimate', 'vy'), ('stateEstimate', 'vz'),
               ('stateEstimate', 'roll'), ('stateEstimate', 'pitch'), ('stateEstimate', 'yaw'),
               ('amctl', 'augX'), ('amctl', 'augY'), ('amctl', 'augZ'))
_UINT16_LOGS = (('supervisor', 'info'), ('amctl', 'seq'), ('amapp', 's1Us'), ('amapp', 's2Us'))
_PARAMS = (ParamVariable('amapp', 'timeoutMs', 'uint16_t'),
           ParamVariable('amapp', 'servoMaxRad', 'float'),
           ParamVariable('stabilizer', 'controller', 'uint8_t', read_only=True),
           ParamVariable('pm', 'lowVoltage', 'float'),
           ParamVariable('amapp', 'version', 'uint8_t', read_only=True))


def _log_names() -> list[tuple[str, str]]:
    names = [tuple(v.split('.')) for g in FAST_GROUPS + SLOW_GROUPS + SERVO_GROUPS
             for v in g.variables]
    return names + [n for n in _EXTRA_LOGS if n not in names] + [('supervisor', 'info')]


class SimBackend:
    """A :class:`~aerial_manipulator.crazyflie.backend.VehicleBackend` over a Simulator.

    Parameters
    ----------
    simulator : Simulator
        Built and reset by the caller (landed and disarmed, or airborne).
    battery_v : float
        Reported pack voltage, V (the simulator has no battery model).
    on_mocap, on_truth : callable, optional
        ``on_mocap(MocapPose)`` for every Vicon pose that became due; ``on_truth(GroundTruth)``
        every ``truth_period_s`` of sim time.
    app_version : int or None
        The app's ``amapp.version`` param (default the packet VERSION); None leaves the
        param out, as a firmware built without the app (``link_status`` tests).
    servo_max_rad : float
        The app's ``amapp.servoMaxRad`` param at start, rad: servo commands are clamped to
        ±it (0 holds both servos at their centre pulse).
    """

    def __init__(self, simulator, *, battery_v: float = 11.1,
                 on_mocap: Callable | None = None, on_truth: Callable | None = None,
                 truth_period_s: float = 0.01, app_version: int | None = VERSION,
                 servo_max_rad: float = math.pi) -> None:
        self.sim = simulator
        fw = simulator.firmware
        self._firmware_mocap = fw.on_mocap
        fw.on_mocap = lambda *args: None        # the room reaches the vehicle as extpose only
        names = _log_names()
        self.log_variables = [LogVariable(g, n, 'uint16_t' if (g, n) in _UINT16_LOGS
                                          else 'float') for g, n in names]
        self._log_index = {f'{g}.{n}': i for i, (g, n) in enumerate(names)}
        self.param_variables = list(_PARAMS if app_version is not None else _PARAMS[:-1])
        timeout_s = simulator.scfg.firmware.augmentation_timeout_s
        if isinstance(fw, CFirmware):           # firmware_impl c: the app's C receiver too
            self.app = CAugmentationReceiver(fw.claw.lib, timeout_s=timeout_s)
        else:
            self.app = AugmentationReceiver(timeout_s=timeout_s)
        self._params = [round(timeout_s * 1000.0), float(servo_max_rad),
                        0.0 if fw.controller == 'pi' else 1.0,
                        3.2 * simulator.vcfg.quadrotor.battery.cells, app_version]
        self._battery_v = battery_v
        self._pulses = [self._pulse(i, 0.0) for i in range(2)]
        self._forwarded_torque = np.zeros(3)
        self._on_mocap, self._on_truth = on_mocap, on_truth
        self._truth_period_s, self._next_truth = truth_period_s, 0.0
        self._telemetry = fw.telemetry(simulator.time_s)
        self.extposes = 0
        self._pending_payload: float | None = None
        self._latency_s = simulator.scfg.radio.latency_s
        self._seq_line: list[tuple[float, int]] = []    # (firmware delivery time, seq)
        self._applied_seq = 0

    def request_payload(self, payload_kg: float) -> None:
        """Set the physical tip payload (kg) at the next ``advance`` — callable from any
        thread (one float slot; the stepping thread applies it)."""
        self._pending_payload = float(payload_kg)

    # --- time ---------------------------------------------------------------------------
    def time_s(self) -> float:
        return self.sim.time_s

    def advance(self, t_s: float) -> None:
        # 1e-6 of a step absorbs the float drift of the accumulated physics time
        n = math.floor((t_s - self.sim.time_s) / self.sim.dt + 1e-6)
        if n <= 0:
            return
        payload, self._pending_payload = self._pending_payload, None
        if payload is not None:
            self.sim.set_payload(payload)
        out = self.sim.step(n)
        if self._on_mocap is not None:
            for pose in out.mocap:
                self._on_mocap(pose)
        if self._on_truth is not None and self.sim.time_s >= self._next_truth - 1e-9:
            self._next_truth = max(self._next_truth + self._truth_period_s, self.sim.time_s)
            self._on_truth(self.sim.ground_truth())
        self._expire_torque()
        self._telemetry = self.sim.firmware.telemetry(self.sim.time_s)

    def _expire_torque(self) -> None:
        """Rule 4 of the packet: the app's own timeout zeroes the torque it forwarded."""
        if np.any(self._forwarded_torque) and not np.any(self.app.torque(self.sim.time_s)):
            self._forwarded_torque = np.zeros(3)
            self.sim.set_augmentation(self._forwarded_torque, self.sim.time_s, source='ff')

    # --- logs and params ----------------------------------------------------------------
    def read_log(self, index: int) -> float:
        return self._value(self.log_variables[index])

    def _value(self, v: LogVariable) -> float:
        tm, key = self._telemetry, (v.group, v.name)
        axis = {'x': 0, 'y': 1, 'z': 2, 'w': 3}
        if v.group in ('gyro', 'acc'):
            vec = tm.gyro if v.group == 'gyro' else tm.accel
            scale = 180.0 / math.pi if v.group == 'gyro' else 1.0 / GRAVITY_M_S2
            return vec[axis[v.name]] * scale
        if v.group == 'stateEstimate':
            if v.name.startswith('q'):
                return tm.quaternion[axis[v.name[1]]]
            if v.name in axis:
                return tm.position[axis[v.name]]
            if v.name in ('vx', 'vy', 'vz'):
                return tm.velocity[axis[v.name[1]]]
            # the stock firmware's legacy Euler log: degrees, pitch nose-up positive
            rpy = {'roll': 0, 'pitch': 1, 'yaw': 2}[v.name]
            return math.degrees(tm.attitude[rpy]) * (-1.0 if v.name == 'pitch' else 1.0)
        if key == ('pm', 'vbat'):
            return self._battery_v
        if v.group == 'amapp':                           # s1Us, s2Us
            return self._pulses[int(v.name[1]) - 1]
        if key == ('supervisor', 'info'):
            return self.supervisor_bits()
        return self._amctl(v.name)

    def _amctl(self, name: str) -> float:
        tm = self._telemetry
        axes = {'Roll': 0, 'Pitch': 1, 'Yaw': 2}
        if name == 'thrust':
            return tm.thrust_n
        if name == 'seq':
            return self._seq_in_force(tm.stamp)
        if name in ('mx', 'my', 'mz'):
            return tm.moment['xyz'.index(name[1])]
        if name.endswith('Ref'):
            return tm.attitude_ref[('roll', 'pitch', 'yaw').index(name[:-3])]
        if name.startswith('xI1'):
            return tm.rate_integral[axes[name[3:]]]
        if name.startswith('xI2'):
            return tm.attitude_integral[axes[name[3:]]]
        return tm.augmentation['XYZ'.index(name[3])]       # augX/Y/Z

    def _seq_in_force(self, t_s: float) -> int:
        """amctl.seq: the packet whose torque the firmware applies at ``t_s`` — the app
        forwards it through the radio model, so it takes effect ``radio.latency_s`` after
        arrival. (Once the app's own timeout zeroes the torque the seq stays: the bridge's
        heartbeat keeps packets coming well within it, so that is a lost link.)"""
        while self._seq_line and self._seq_line[0][0] <= t_s + 1e-9:
            self._applied_seq = self._seq_line.pop(0)[1]
        return self._applied_seq

    def log_index(self, complete_name: str) -> int:
        return self._log_index[complete_name]

    def get_param(self, index: int) -> float:
        return self._params[index]

    def set_param(self, index: int, value: float) -> None:
        self._params[index] = value
        if self.param_variables[index].name == 'timeoutMs':
            self.app.timeout_s = max(float(value), 1.0) / 1000.0

    # --- commands -----------------------------------------------------------------------
    def setpoint(self, sp: Setpoint) -> None:
        t = self.sim.time_s
        if sp.kind == 'position':
            x, y, z, yaw = sp.values
            self.sim.set_position_setpoint((x, y, z), yaw, t)
        elif sp.kind == 'stop' or (sp.kind == 'rpyt' and sp.values[3] == 0):
            if self.sim.firmware.state in ('flying', 'levelling'):
                self.sim.emergency_stop()
                self.sim.arm(True)                 # stopped, but re-armable by a setpoint
        # velocity / hover / non-zero legacy setpoints are not modelled by the firmware

    def external_pose(self, position_m, quaternion_xyzw) -> None:
        if quaternion_xyzw is None:
            quaternion_xyzw = self._telemetry.quaternion
        t = self.sim.time_s
        self._firmware_mocap(t, MocapPose(t, tuple(float(v) for v in position_m),
                                          tuple(float(v) for v in quaternion_xyzw)))
        self.extposes += 1

    def app_packet(self, data: bytes) -> bytes | None:
        t = self.sim.time_s
        before = self.app.accepted
        ack = self.app.receive(data, t)
        if self.app.accepted > before:
            self._forwarded_torque = self.app.torque(t)
            self.sim.set_augmentation(self._forwarded_torque, t, source='ff')
            self._seq_line.append((t + self._latency_s, self.app.last_seq_applied))
            if self.app.servo_rad is not None:
                limit = float(self._params[1])
                angles = np.clip(self.app.servo_rad, -limit, limit)
                self.sim.set_arm_command(angles, t)
                self._pulses = [self._pulse(i, a) for i, a in enumerate(angles)]
        return ack

    def _pulse(self, index: int, angle_rad: float) -> int:
        """The app's pulse for a servo angle: the C law's own with ``firmware_impl: c``."""
        fw = self.sim.firmware
        if isinstance(fw, CFirmware):
            return servo_pulse_us_c(fw.claw.lib, index, angle_rad)
        return servo_pulse_us(self.sim.vcfg, index, angle_rad)

    def request_arming(self, arm: bool) -> bool:
        """The supervisor's arming request: accepted; a request for the state the vehicle is
        already in changes nothing (arming a flying vehicle must not reset it to idle)."""
        armed = bool(self.supervisor_bits() >> SupervisorBit.IS_ARMED & 1)
        if bool(arm) != armed:
            self.sim.arm(bool(arm))
        return True

    def emergency_stop(self) -> None:
        self.sim.emergency_stop()

    def supervisor_bits(self) -> int:
        state = self.sim.firmware.state
        bits = 1 << SupervisorBit.CAN_BE_ARMED
        if state in ('idle', 'flying', 'levelling', 'timeout'):
            bits |= 1 << SupervisorBit.IS_ARMED | 1 << SupervisorBit.CAN_FLY
        if state in ('flying', 'levelling'):
            bits |= 1 << SupervisorBit.IS_FLYING
        if state == 'stopped':
            bits |= 1 << SupervisorBit.IS_LOCKED
        return bits
