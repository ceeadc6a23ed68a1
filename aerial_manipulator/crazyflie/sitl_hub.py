"""The simulator as the physics of the real Crazyflie firmware (SITL), relaying cflib to it.

:class:`SitlHub` starts the SITL executable (:mod:`~aerial_manipulator.crazyflie.sitl_build`)
as a child process pointed at a UDP port of its own, answers its handshake and then, on one
thread, in wall time at the physics rate (1 kHz):

1. sends the IMU sample of the simulator's sensor model (noise, bias) quantised as the
   protocol wants (:func:`~aerial_manipulator.crazyflie.sitl_protocol.encode_imu`) — each one
   releases one stabilizer step of the firmware — and every ``baro_every`` steps the
   barometer at the vehicle's height;
2. advances the physics one step under the latest motor duties of the firmware, each turned
   into rotor thrust by the vehicle's motor curve and into the squared speed command of the
   plant (``u = f / k_F``, then the plant's motor lag); the app's servo pulses (a SITL build
   with the app) become the servos' commands;
3. relays CRTP: datagrams from cflib (``udp://host:cflib_port``) go to the firmware, the
   firmware's non-port-9 datagrams go back to the last cflib peer.

With ``motor_wait_s`` > 0 each step waits (at most that long, wall time) for the firmware's
motor packet of the IMU sample it sent before the next one goes out, once the firmware has
answered a first one. Free-running (0, the default), a firmware process the host does not
schedule in time misses IMU samples (on a loaded 2-core host it answered 45–69 % of them at
half real time), and its stabilizer runs on fewer, irregular steps, each missed one holding
the last duties a step longer — an actuation delay that varies with the load. Waiting, a
late firmware slows the hub instead (fewer steps per wall second: at real time on that host
the hub then ran at about 0.4, so it is for runs below real time). A wait that runs out is
counted (:attr:`HubStats.motor_timeouts`) and the step goes on.

The firmware's clock is the hub's: its FreeRTOS tick counts the hub's steps (the build's
tick patch reads them from a shared page, :func:`~aerial_manipulator.crazyflie.sitl_build.
_patch_tick_to_sim`), so firmware time is simulation time. The wall clock paces the hub: a
step is due every ``dt / real_time_factor`` of wall time (0.5: the vehicle at half speed,
the ground's wall-clock work twice as fast against it). When the host stalls the hub it
catches up: at most ``max_catch_up`` steps at once (a burst of sensor packets queues ahead of
the ground's CRTP in the firmware's 5-deep receive queue), relaying CRTP between bursts, until
it is on time again; a lag longer than ``max_lag_s`` (a host that cannot keep up, not a
stall) is dropped instead (counted in :attr:`HubStats.resyncs`). Why catch up rather than
drop: on a 2-core host running the firmware, the hub and the ground graph the hub stalls for
a few milliseconds dozens of times a second; a dropped lag is time lost for the vehicle while
the ground's wall-clock work goes on (docs/sitl.md measures both rules). Caught up, a stall
costs the firmware a few steps in a burst (the duties it answers apply a step or two late),
and simulated time keeps pace with the wall clock. Simulation time is the number of IMU
samples times ``dt``, as the firmware's stabilizer counts it; :attr:`HubStats.lag_max_steps`
is the longest lag caught up.

A firmware that has not calibrated ``start_timeout_s`` after its start is ended and started
again (:attr:`HubStats.restarts`). If the firmware process exits, :attr:`exit_code` is set
and ``on_exit(code)`` is called from the hub's thread; the hub stops stepping. Its
stdout/stderr go to ``log_path``.
"""
from __future__ import annotations

import ctypes
import logging
import mmap
import os
import select
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from aerial_manipulator.crazyflie import sitl_build as sb
from aerial_manipulator.crazyflie import sitl_protocol as sp

_log = logging.getLogger(__name__)


@dataclass
class HubStats:
    """Counters of a hub (ints; read from any thread)."""

    steps: int = 0
    motor_packets: int = 0
    to_firmware: int = 0
    to_cflib: int = 0
    dropped_before_ready: int = 0
    refused: int = 0
    resyncs: int = 0
    lag_max_steps: int = 0
    motor_timeouts: int = 0
    restarts: int = 0
    calibrated: bool = False


def pace(now: float, due: float, dt: float, max_burst: int,
         max_lag_steps: int) -> tuple[int, int, float]:
    """The hub's pacing (module docstring): at wall time ``now`` (s) with the next step
    ``due`` (s), steps of ``dt`` s of wall time each, return (steps to run now, the lag in
    whole steps — −1 when it was dropped —, the new due time).

    On time (``now ≥ due``, lag 0) one step; behind by ``lag`` steps, ``min(lag + 1,
    max_burst)``, so that a lag of L closes after about L / (max_burst − 1) passes; a lag over
    ``max_lag_steps`` is dropped: one step, due again one ``dt`` from ``now``."""
    lag = int((now - due) / dt)
    if lag > max_lag_steps:
        return 1, -1, now + dt
    steps = min(lag + 1, max_burst)
    return steps, lag, due + steps * dt


def _die_with_parent() -> None:
    """In the firmware's process before exec: SIGTERM it when the thread that started it ends
    (Linux PR_SET_PDEATHSIG), so a killed node or test leaves no firmware running."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)
    except OSError:
        pass


class SitlHub:
    """Physics and CRTP relay for one SITL firmware process (module docstring).

    Parameters
    ----------
    simulator : Simulator
        Reset by the caller (landed, disarmed).
    binary : Path
        The SITL ``cf2`` executable.
    sysid : dict
        The vehicle's ``quadSysId`` values (its motor curve), as built into the binary.
    cflib_host, cflib_port : str, int
        Where cflib's ``udp://`` reaches the firmware; port 0 = a free one (:attr:`uri`).
    physics_port : int
        UDP port of the firmware ↔ physics link on 127.0.0.1; 0 = a free one.
    real_time_factor : float
        Simulated seconds per wall second, in (0, 1].
    on_mocap, on_truth, on_advance, on_exit : callable, optional
        ``on_mocap(MocapPose)``, ``on_truth(GroundTruth)`` every ``truth_period_s`` of sim
        time, ``on_advance(t_s)`` every ``advance_every`` steps, ``on_exit(returncode)``.
    motor_wait_s : float
        Longest wall-clock wait for the firmware's motor packet after each IMU sample, s
        (module docstring); 0 = do not wait.
    max_catch_up : int
        Most steps run at once when behind (module docstring).
    max_lag_s : float
        Longest lag behind the wall clock that is caught up, s of wall time; a longer one is
        dropped (a resync).
    """

    def __init__(self, simulator, binary: Path, sysid: dict, *, cflib_host: str = '127.0.0.1',
                 cflib_port: int = 19850, physics_port: int = 0, log_path: Path | None = None,
                 on_mocap: Callable | None = None, on_truth: Callable | None = None,
                 truth_period_s: float = 0.01, on_advance: Callable | None = None,
                 advance_every: int = 5, on_exit: Callable | None = None,
                 baro_every: int = 10, max_catch_up: int = 3,
                 start_timeout_s: float = 10.0, real_time_factor: float = 1.0,
                 motor_wait_s: float = 0.0, max_lag_s: float = 0.1) -> None:
        self.sim = simulator
        self._binary, self._log_path = Path(binary), log_path
        self._curve = sp.motor_curve(sysid)
        self._k_f = simulator.vcfg.quadrotor.thrust_coefficient_n_per_rad2_s2
        self._phys = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._phys.bind(('127.0.0.1', int(physics_port)))
        self._cflib = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._cflib.bind((cflib_host, int(cflib_port)))
        for s in (self._phys, self._cflib):
            s.setblocking(False)
        self._fw_addr = None
        self._cflib_peer = None
        self._u_sq = [0.0] * 4
        self._pending_payload: float | None = None
        self.motor_counts = (0, 0, 0, 0)
        self.servo_pulses = (0, 0)
        self._servo_cmd = list(simulator.plant.servo_state.angle)   # the rest position
        self._cb = (on_mocap, on_truth, on_advance, on_exit)
        self._truth_period_s, self._next_truth = truth_period_s, 0.0
        self._advance_every, self._baro_every = max(1, advance_every), max(1, baro_every)
        self._max_catch_up = max(1, max_catch_up)
        if not 0.0 <= max_lag_s <= 1.0:
            raise ValueError(f'max_lag_s must be in [0, 1] s, got {max_lag_s!r}')
        if not 0.0 < real_time_factor <= 1.0:
            raise ValueError(f'real_time_factor must be in (0, 1], got {real_time_factor!r}')
        self._wall_per_step_s = simulator.dt / float(real_time_factor)
        self._max_lag_steps = max(self._max_catch_up, int(max_lag_s / self._wall_per_step_s))
        if not 0.0 <= motor_wait_s <= 1.0:
            raise ValueError(f'motor_wait_s must be in [0, 1] s, got {motor_wait_s!r}')
        self._motor_wait_s = float(motor_wait_s)
        self._proc: subprocess.Popen | None = None
        self._spawned_at = 0.0
        self._start_timeout_s = float(start_timeout_s)
        self._stop = threading.Event()
        self.ready = threading.Event()
        self.exit_code: int | None = None
        self.stats = HubStats()
        self._thread: threading.Thread | None = None
        self.native_id: int | None = None
        self._clock_file, self._clock = self._open_clock()

    @staticmethod
    def _open_clock() -> tuple[str, mmap.mmap]:
        """The shared page whose first uint32 is the step count: the firmware's tick reads it
        (:func:`~aerial_manipulator.crazyflie.sitl_build._patch_tick_to_sim`), so firmware
        time is this hub's simulation time."""
        fd, path = tempfile.mkstemp(prefix='am_sitl_clock_')
        try:
            os.write(fd, bytes(mmap.PAGESIZE))
            return path, mmap.mmap(fd, mmap.PAGESIZE)
        finally:
            os.close(fd)

    # ------------------------------------------------------------------ lifecycle
    @property
    def physics_port(self) -> int:
        return self._phys.getsockname()[1]

    @property
    def uri(self) -> str:
        host, port = self._cflib.getsockname()
        return f'udp://{host}:{port}'

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def start(self) -> 'SitlHub':
        """Start the firmware process and the hub's thread; returns self."""
        self._spawn()
        self._thread = threading.Thread(target=self._run, name='SitlHub', daemon=True)
        self._thread.start()
        return self

    def _spawn(self) -> None:
        out = open(self._log_path, 'ab') if self._log_path else subprocess.DEVNULL
        argv = [str(self._binary), str(self.physics_port), '127.0.0.1']
        if self._log_path and shutil.which('stdbuf'):
            argv = ['stdbuf', '-oL', *argv]          # line-buffered: a killed run's log is whole
        env = {**os.environ, sb.SIM_CLOCK_ENV: self._clock_file}
        self._proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env,
                                      stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        if out is not subprocess.DEVNULL:
            out.close()
        self._fw_addr = None
        self._spawned_at = time.monotonic()

    def _end_process(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()

    def tap_truth(self, listener: Callable) -> None:
        """Also call ``listener(GroundTruth)`` at every ground-truth sample (after
        ``on_truth``), on the hub's thread — for recorders of a flight."""
        on_mocap, on_truth, on_advance, on_exit = self._cb

        def both(truth) -> None:
            if on_truth is not None:
                on_truth(truth)
            listener(truth)
        self._cb = (on_mocap, both, on_advance, on_exit)

    def request_payload(self, payload_kg: float) -> None:
        """Set the physical tip payload (kg) before the next step — callable from any thread
        (one float slot; the hub's thread applies it)."""
        self._pending_payload = float(payload_kg)

    def wait_ready(self, timeout_s: float = 30.0) -> bool:
        """True once the firmware has shaken hands and found its gyro bias."""
        return self.ready.wait(timeout_s)

    def stop(self) -> None:
        """Stop the thread, end the firmware process, close the sockets."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._end_process()
        self._phys.close()
        self._cflib.close()
        self._clock.close()
        try:
            os.unlink(self._clock_file)
        except OSError:
            pass

    @property
    def wall_per_step_s(self) -> float:
        """Wall time per step, s (``dt / real_time_factor``)."""
        return self._wall_per_step_s

    def __enter__(self) -> 'SitlHub':
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ the loop
    def _run(self) -> None:
        self.native_id = threading.get_native_id()   # the benchmark reads its CPU in /proc
        dt = self._wall_per_step_s
        due = time.monotonic()
        next_poll = due
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_poll:
                next_poll = now + 0.05
                if self._check_exit():
                    return
                if not self.ready.is_set() and now - self._spawned_at > self._start_timeout_s:
                    self._restart()
            if now < due or self._fw_addr is None:
                self._receive(max(0.0, min(due - now, 0.01)))
                continue
            steps, lag, due = pace(now, due, dt, self._max_catch_up, self._max_lag_steps)
            if lag < 0:
                self.stats.resyncs += 1
            elif lag > self.stats.lag_max_steps:
                self.stats.lag_max_steps = lag
            for _ in range(steps):
                answered = self.stats.motor_packets
                self._step()
                if answered and self._motor_wait_s > 0.0:
                    self._await_motors(answered)
            self._receive(0.0)

    def _await_motors(self, answered: int) -> None:
        """Relay until the firmware's motor packet for the sample just sent (the count
        passes ``answered``) or ``motor_wait_s`` of wall time ran out (counted)."""
        end = time.monotonic() + self._motor_wait_s
        while self.stats.motor_packets == answered and not self._stop.is_set():
            left = end - time.monotonic()
            if left <= 0.0:
                self.stats.motor_timeouts += 1
                return
            self._receive(min(left, 0.005))

    def _restart(self) -> None:
        """A start that never calibrated (the fork's start-up now and then stalls before its
        sensor task runs): end that process, start a fresh one on the same port."""
        self.stats.restarts += 1
        _log.warning('SITL firmware (pid %d) not calibrated after %.0f s: restarting it',
                     self._proc.pid, self._start_timeout_s)
        self._end_process()
        self._spawn()

    def _check_exit(self) -> bool:
        code = self._proc.poll()
        if code is None:
            return False
        self.exit_code = code
        _log.error('SITL firmware (pid %d) exited with %d', self._proc.pid, code)
        if self._cb[3] is not None:
            self._cb[3](code)
        return True

    def _step(self) -> None:
        on_mocap, on_truth, on_advance, _ = self._cb
        sim = self.sim
        if self._pending_payload is not None:
            payload, self._pending_payload = self._pending_payload, None
            sim.set_payload(payload)
        on = any(self._u_sq)
        out = sim.step_external(self._u_sq, motors_on=on)
        imu = out.imu[0]
        self._send_fw(sp.encode_imu(imu.accel, imu.gyro))
        self.stats.steps += 1
        k = self.stats.steps
        struct.pack_into('<I', self._clock, 0, k & 0xFFFFFFFF)    # the firmware's tick
        if k % self._baro_every == 0:
            self._send_fw(sp.encode_baro(float(sim.plant.data.qpos[2])))
        if on_mocap is not None:
            for pose in out.mocap:
                on_mocap(pose)
        if on_truth is not None and sim.time_s >= self._next_truth - 1e-9:
            self._next_truth = max(self._next_truth + self._truth_period_s, sim.time_s)
            on_truth(sim.ground_truth())
        if on_advance is not None and k % self._advance_every == 0:
            on_advance(sim.time_s)

    def _send_fw(self, datagram: bytes) -> None:
        try:
            self._phys.sendto(datagram, self._fw_addr)
        except OSError as exc:                       # the process is gone: _check_exit says
            _log.debug('send to firmware failed: %s', exc)

    def _receive(self, timeout_s: float) -> None:
        ready, _, _ = select.select([self._phys, self._cflib], [], [], timeout_s)
        for sock in ready:
            while True:
                try:
                    data, peer = sock.recvfrom(64)
                except (BlockingIOError, ConnectionError):
                    break
                if sock is self._phys:
                    self._from_firmware(data, peer)
                else:
                    self._from_cflib(data, peer)

    def _from_firmware(self, data: bytes, peer) -> None:
        if data == sp.HANDSHAKE:
            self._fw_addr = peer
            self._phys.sendto(sp.HANDSHAKE, peer)
            return
        if sp.is_sim_packet(data):
            pulses = sp.decode_servos(data)
            if pulses is not None:
                self._servo_command(pulses)
                return
            counts = sp.decode_motors(data)
            if counts is None:                       # the one-byte "gyro bias found"
                self.stats.calibrated = True
                self.ready.set()
                return
            self.motor_counts = counts
            self.stats.motor_packets += 1
            self._u_sq = [self._curve.thrust_n(c) / self._k_f for c in counts]
            return
        if self._cflib_peer is not None:
            try:
                self._cflib.sendto(data, self._cflib_peer)
                self.stats.to_cflib += 1
            except OSError as exc:
                _log.debug('send to cflib failed: %s', exc)

    def _servo_command(self, pulses) -> None:
        """The app's servo pulses → the plant's servo commands (a servo not commanded yet
        holds its angle)."""
        self.servo_pulses = tuple(pulses)
        angles = sp.servo_angles(pulses, self.sim.vcfg.servo_pwm)
        self._servo_cmd = [c if a is None else a for c, a in zip(self._servo_cmd, angles)]
        self.sim.plant.set_servo_commands(self._servo_cmd)

    def _from_cflib(self, data: bytes, peer) -> None:
        self._cflib_peer = peer
        if self._fw_addr is None or not self.ready.is_set():
            self.stats.dropped_before_ready += 1
            return
        if not 1 <= len(data) <= 31 or sp.is_sim_packet(data):
            self.stats.refused += 1                  # the ground may not inject sensors
            return
        self._send_fw(data)
        self.stats.to_firmware += 1

