"""The simulator with its whole vehicle loop compiled (``firmware_impl='compiled'``).

:class:`CompiledSimulator` is a :class:`~aerial_manipulator.sim.simulator.Simulator` — same
API, same behaviour — whose :meth:`step` runs ``firmware/host/am_sim_loop.c``
(:mod:`.loop_native`) for all ``n`` physics steps in one call: radio uplink delivery, Vicon
poses, IMU samples, the onboard estimator, the supervisor and the C law of ``firmware/src/law``
at 500 Hz (the ``firmware_impl='c'`` model: float32 law, double estimator), motor lag, servo
law, 100 Hz logs into the downlink, ``mj_step`` and the Vicon capture. Python acts only between
calls: commands go into the C uplink (``set_*``), and the call's IMU samples, delivered poses
and delivered logs come back as lazy sequences (an item becomes an
:class:`~.sensors.ImuSample` / :class:`~.sensors.MocapPose` / :class:`~.firmware.Telemetry`
when read).

Reference: ``Simulator(..., firmware_impl='c')`` flies the same models in Python; the noise
comes from the same seeded streams (``SeedSequence(seed).spawn(2)``, drawn by numpy in the
same 4096-row blocks and handed to the loop), so the same seed and commands give the same
trajectory (test/test_sim_compiled.py bounds the difference).

:meth:`step_external` (a firmware outside the simulator, SITL) is not offered: use
``firmware_impl`` 'python'. The Python sensor objects ``imu`` / ``mocap`` exist (the base
class builds them) but the loop samples and queues on its own: read the step outputs.
"""
from __future__ import annotations

import ctypes as C

import numpy as np

from aerial_manipulator.checks import finite_scalar
from aerial_manipulator.errors import ConfigError, InputError
from aerial_manipulator.firmware_app import claw
from aerial_manipulator.model.manipulator import GRAVITY_M_S2
from aerial_manipulator.sim import loop_native as native
from aerial_manipulator.sim.loop_state import (IMU_ROWS, KINDS, LOG_ROWS, POSE_ROWS,
                                               LoopFirmware, LoopPlant, Rows)
from aerial_manipulator.sim.sensors import Imu
from aerial_manipulator.sim.simulator import Simulator, StepOutput, _finite_floats

_PAD = {2: (0.0,), 3: ()}
_NAMES = {'position': 'position', 'attitude': 'attitude_rad', 'arm': 'angles', 'ff': 'torque_nm',
          'l1': 'torque_nm'}
IMPLS = ('python', 'c', 'compiled')    # make_simulator's firmware_impl
_new = tuple.__new__
BLOCK = 4096        # noise rows per draw, as sensors.NoiseBlock
CAPACITY = 4096     # rows of each output buffer


class CompiledSimulator(Simulator):
    """See the module doc; constructor as :class:`Simulator` (no ``firmware_impl``)."""

    def __init__(self, vehicle_cfg, sim_cfg, *, seed: int = 0,
                 payload_kg: float = 0.0) -> None:
        self.vcfg, self.scfg = vehicle_cfg, sim_cfg
        self.seed = int(seed)
        self._lib = native.load(vehicle_cfg)
        self._ctx = native.SimCtx()
        self._addr = C.addressof(self._ctx)
        self.plant = LoopPlant(self._ctx, vehicle_cfg, sim_cfg, payload_kg=payload_kg)
        self.firmware = LoopFirmware(self._lib, self._ctx, vehicle_cfg, sim_cfg)
        self.dt = self.plant.dt
        self._imu_every = round(1.0 / (sim_cfg.imu.rate_hz * self.dt))
        self._ctrl_every = max(1, round(1.0 / (vehicle_cfg.baseline_pi.rate_hz * self.dt)))
        self._log_every = max(1, round(1.0 / (sim_cfg.radio.log_rate_hz * self.dt)))
        self._sensordata = self.plant.data.sensordata
        self._buffers()
        self._constants()
        self._run, self._put = native.hot_calls(vehicle_cfg)
        self._time = C.c_double.from_address(self.plant.data._address
                                             + self._lib.data_time_offset)
        self.reset()

    def _buffers(self) -> None:
        c = self._ctx
        self._noise = (np.zeros((BLOCK, 6)), np.zeros((BLOCK, 6)))
        self._out = (np.zeros((CAPACITY, native.IMU)), np.zeros((CAPACITY, native.POSE)),
                     np.zeros((CAPACITY, native.TEL)))
        ptr = C.POINTER(C.c_double)
        c.imu_noise, c.mocap_noise = (a.ctypes.data_as(ptr) for a in self._noise)
        c.imu_out, c.mocap_out, c.log_out = (a.ctypes.data_as(ptr) for a in self._out)
        c.out_cap = CAPACITY
        c.m, c.d = self.plant.model._address, self.plant.data._address

    def _constants(self) -> None:
        """The configs' numbers, computed by the same expressions as the Python models."""
        c, s, p, fw = self._ctx, self.scfg, self.plant, self.scfg.firmware
        c.dt, c.lag, c.k_f, c.w_min, c.w_max = p.dt, p._lag, p._k_f, p._w_min, p._w_max
        sp = p._servo_params
        c.servo_lead, c.servo_kv, c.servo_kp = p._servo_lead, sp.k_vis_1_s, sp.k_p_1_s2
        c.servo_tc, c.servo_ta = sp.control_saturation_rad_s2, sp.torque_saturation_rad_s2
        for i, (lo, hi) in enumerate(p._servo_limits):
            c.servo_lo[i], c.servo_hi[i] = lo, hi
        imu = Imu(s.imu, np.random.default_rng(0))     # its constants only
        c.imu_period, c.imu_sg, c.imu_sa = imu.period_s, imu._sg, imu._sa
        c.imu_bg[:], c.imu_ba[:] = imu._bg, imu._ba
        m = s.mocap
        windows = list(zip(m.dropout_starts_s, m.dropout_durations_s))
        self._check_fits(windows)
        c.mocap_period, c.mocap_sp = 1.0 / m.rate_hz, m.position_noise_m
        c.mocap_sr = m.attitude_noise_rad
        c.mocap_latency, c.n_windows = float(m.latency_s), len(windows)
        for i, (start, dur) in enumerate(windows):
            c.drop_lo[i], c.drop_hi[i] = start, start + dur
        c.radio_latency = float(s.radio.latency_s)
        c.mahony_kp, c.mahony_ki = fw.mahony_kp_1_s, fw.mahony_ki_1_s2
        c.mocap_gain = fw.mocap_attitude_gain_1_s
        q, dt = fw.kalman_accel_noise_m_s2 ** 2, imu.period_s
        c.kf_h2, c.kf_q4, c.kf_q3, c.kf_q2 = (0.5 * dt * dt, 0.25 * q * dt ** 4,
                                              0.5 * q * dt ** 3, q * dt * dt)
        c.kf_rp = fw.kalman_position_noise_m ** 2
        c.setpoint_timeout, c.motors_off_timeout = fw.setpoint_timeout_s, fw.motors_off_timeout_s
        c.arm_timeout, c.gravity = fw.arm_command_timeout_s, GRAVITY_M_S2
        c.imu_every, c.ctrl_every, c.log_every = (self._imu_every, self._ctrl_every,
                                                  self._log_every)
        c.controller = claw.CONTROLLERS[fw.controller]
        self._lib.am_params_default(C.byref(c.law_params))
        c.law_params.level_descent_m_s = fw.level_descent_rate_m_s
        for rx in c.rx:   # CFirmware's holds: am_rx_init(100 ms), then the configured timeout
            self._lib.am_rx_init(C.byref(rx), 100)
            rx.timeout_us = int(round(fw.augmentation_timeout_s * 1000.0 * 1000.0))

    def _check_fits(self, windows) -> None:
        s = self.scfg
        if len(windows) > native.WINDOWS:
            raise ConfigError(f'mocap: the compiled loop takes at most {native.WINDOWS} dropout '
                              f'windows, got {len(windows)}')
        for name, n in (('mocap.latency_s x mocap.rate_hz', s.mocap.latency_s * s.mocap.rate_hz),
                        ('radio.latency_s x radio.log_rate_hz',
                         s.radio.latency_s * s.radio.log_rate_hz)):
            if n + 2 >= native.QUEUE:
                raise ConfigError(f'{name} = {n:g} samples in flight: the compiled loop '
                                  f'queues fewer than {native.QUEUE - 2}')

    # ------------------------------------------------------------ lifecycle
    def reset(self, **kwargs) -> None:
        """As :meth:`Simulator.reset` (fresh noise streams, queues and Vicon schedule)."""
        c = self._ctx
        c.up_head = c.up_count = c.mo_head = c.mo_count = c.dn_head = c.dn_count = 0
        c.mocap_k, c.mocap_next, c.step_count = 0, 0.0, 0
        c.imu_noise_rows = c.imu_noise_pos = c.mocap_noise_rows = c.mocap_noise_pos = 0
        seqs = np.random.SeedSequence(self.seed).spawn(2)
        self._rngs = (np.random.default_rng(seqs[0]), np.random.default_rng(seqs[1]))
        super().reset(**kwargs)

    @property
    def time_s(self) -> float:
        """Simulation time, s (read from the MjData in place)."""
        return self._time.value

    # ------------------------------------------------------------- commands
    def _send(self, kind: str, value, n: int, b, b_name: str | None, stamp) -> None:
        """Queue a command on the uplink. Plain tuples and lists of numbers go straight to C
        (which refuses a non-finite number); anything else, or a refusal, takes the
        :class:`Simulator`'s checks, which raise the InputError naming the argument."""
        code = -2
        if type(value) in (tuple, list) and len(value) == n:
            try:
                code = self._put(self._addr, KINDS[kind], *value, *_PAD[n], b, stamp)
            except TypeError:
                pass
        if code == -2:
            a = _finite_floats(_NAMES[kind], value, n)
            b = finite_scalar(b_name, b) if b_name else 0.0
            code = self._put(self._addr, KINDS[kind], *a, *_PAD[n], b,
                             finite_scalar('stamp', stamp))
        if code < 0:
            raise InputError(f'{native.UPLINK} commands are already in flight on the radio '
                             'uplink: step the simulator before sending more')

    def set_position_setpoint(self, position, yaw_rad: float, stamp: float) -> None:
        self._send('position', position, 3, yaw_rad, 'yaw_rad', stamp)

    def set_attitude_setpoint(self, attitude_rad, z_m: float, stamp: float) -> None:
        self._send('attitude', attitude_rad, 3, z_m, 'z_m', stamp)

    def set_arm_command(self, angles, stamp: float) -> None:
        self._send('arm', angles, 2, 0.0, None, stamp)

    def set_augmentation(self, torque_nm, stamp: float, source: str = 'ff') -> None:
        if source not in ('ff', 'l1'):
            raise InputError(f"source must be 'ff' or 'l1', got {source!r}")
        self._send(source, torque_nm, 3, 0.0, None, stamp)

    # ------------------------------------------------------------------ step
    def step(self, n: int = 1) -> StepOutput:
        """Advance ``n`` physics steps in the compiled loop (see :meth:`Simulator.step`)."""
        n = int(n)
        done, imu, poses, logs = self._run(self._addr, n)
        if done == n:   # (tuple.__new__: a NamedTuple's own __new__ is a Python frame)
            return _new(StepOutput, (Rows(imu, IMU_ROWS) if imu else [],
                                     Rows(poses, POSE_ROWS) if poses else [],
                                     Rows(logs, LOG_ROWS) if logs else []))
        return self._step_slow(n, done, [imu, poses, logs])

    def _step_slow(self, n: int, done: int, rows: list) -> StepOutput:
        """The steps left after a call that stopped early: refill the noise, keep going."""
        parts, last = [[], [], []], done
        while True:
            for acc, data in zip(parts, rows):
                acc.append(data or b'')
            if done >= n:
                break
            if not self._refill() and last == 0:
                raise RuntimeError('the compiled loop made no progress (a queue is full)')
            last, *rows = self._run(self._addr, n - done)
            done += last
        return StepOutput(*(Rows(b''.join(p), kind)
                            for p, kind in zip(parts, (IMU_ROWS, POSE_ROWS, LOG_ROWS))))

    def _refill(self) -> bool:
        """Draw the next noise block of each exhausted stream (as NoiseBlock does)."""
        c, any_ = self._ctx, False
        for name, buf, rng in zip(('imu', 'mocap'), self._noise, self._rngs):
            if getattr(c, f'{name}_noise_pos') >= getattr(c, f'{name}_noise_rows'):
                buf[:] = rng.standard_normal((BLOCK, 6))
                setattr(c, f'{name}_noise_rows', BLOCK)
                setattr(c, f'{name}_noise_pos', 0)
                any_ = True
        return any_

    def step_external(self, u_sq, *, motors_on: bool) -> StepOutput:
        raise ConfigError("step_external (a firmware outside the simulator) needs "
                          "firmware_impl 'python' or 'c', not 'compiled'")


def make_simulator(vehicle_cfg, sim_cfg, *, seed: int = 0, payload_kg: float = 0.0,
                   firmware_impl: str = 'python') -> Simulator:
    """A :class:`Simulator` flying ``firmware_impl`` 'python' or 'c', or the
    :class:`CompiledSimulator` for 'compiled' (one of :data:`IMPLS`)."""
    if firmware_impl == 'compiled':
        return CompiledSimulator(vehicle_cfg, sim_cfg, seed=seed, payload_kg=payload_kg)
    return Simulator(vehicle_cfg, sim_cfg, seed=seed, payload_kg=payload_kg,
                     firmware_impl=firmware_impl)
