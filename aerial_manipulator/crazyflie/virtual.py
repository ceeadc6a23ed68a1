"""A virtual Crazyflie: answers CRTP over UDP as the firmware does, for a vehicle backend.

cflib's ``udp://HOST:PORT`` driver sends one CRTP packet per datagram (header byte + ≤ 30
bytes) and expects the same back. :class:`VirtualCrazyflie` binds that port and answers
what an unmodified ``SyncCrazyflie('udp://127.0.0.1:19850')`` asks during connection (link
source magic, protocol version 12, log reset, log and param TOC V2 with CRC for cflib's
cache, zero memories, every parameter value) and after it: log blocks with periodic data,
param read/write, generic and legacy commander setpoints, localization extpos/extpose,
the app channel, supervisor arming/emergency stop, link echo (cflib pings at 10 Hz).

One thread owns the socket and the backend: it advances the backend to the current vehicle
time (wall clock × ``real_time_factor``; 0 = as fast as possible), sends the log packets
that are due, and handles datagrams in arrival order. Malformed packets (wrong size for
their command) and unknown ones (port/channel/command not served) are counted in
:attr:`stats` and ignored. :meth:`pause` stops answering (incoming packets are lost, no
logs go out) while the vehicle keeps running: a link loss as the bridge sees it.

The protocol tables are in :mod:`aerial_manipulator.crazyflie.protocol`; the vehicle in a
:class:`~aerial_manipulator.crazyflie.backend.VehicleBackend`.
"""
from __future__ import annotations

import logging
import select
import socket
import threading
import time
from dataclasses import dataclass

from aerial_manipulator.checks import finite_scalar
from aerial_manipulator.crazyflie import protocol as p
from aerial_manipulator.crazyflie.backend import VehicleBackend
from aerial_manipulator.crazyflie.crtp_services import Malformed, Services, Unknown
from aerial_manipulator.errors import InputError

_log = logging.getLogger(__name__)
DEFAULT_PORT = 19850


@dataclass
class LinkStats:
    """Packet counters of a virtual Crazyflie (read them from any thread; ints are atomic)."""

    received: int = 0
    sent: int = 0
    malformed: int = 0
    unknown: int = 0
    lost_while_paused: int = 0


class VirtualCrazyflie:
    """CRTP-over-UDP responder in front of ``backend``.

    Parameters
    ----------
    backend : VehicleBackend
        The vehicle: log/param variables and the effect of commands.
    host, port : str, int
        UDP address to bind; ``port=0`` picks a free one (see :attr:`address`).
    real_time_factor : float
        Vehicle seconds per wall-clock second (1.0 = real time); 0 runs the vehicle as fast
        as the loop allows, advancing ``lockstep_s`` of vehicle time per loop pass.
    lockstep_s : float
        Vehicle time per pass when ``real_time_factor`` is 0, s.
    on_advance : callable, optional
        ``on_advance(t_s)`` after every advance of the vehicle (on this object's thread).
    """

    def __init__(self, backend: VehicleBackend, *, host: str = '127.0.0.1',
                 port: int = DEFAULT_PORT, real_time_factor: float = 1.0,
                 lockstep_s: float = 0.002, on_advance=None) -> None:
        self._rtf = finite_scalar('real_time_factor', real_time_factor)
        if self._rtf < 0.0:
            raise InputError(f'real_time_factor must be >= 0, got {self._rtf}')
        self._lockstep_s = finite_scalar('lockstep_s', lockstep_s)
        self._backend = backend
        self._on_advance = on_advance
        self._services = Services(backend)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, int(port)))
        self._sock.setblocking(False)
        self._peer = None
        self._paused_until = 0.0
        self._frozen = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.stats = LinkStats()

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) actually bound."""
        return self._sock.getsockname()

    @property
    def uri(self) -> str:
        host, port = self.address
        return f'udp://{host}:{port}'

    @property
    def services(self) -> Services:
        """The CRTP services (log blocks, counters of accepted commands)."""
        return self._services

    def start(self) -> 'VirtualCrazyflie':
        """Start the responder thread; returns self."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name='VirtualCrazyflie',
                                            daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._sock.close()

    def __enter__(self) -> 'VirtualCrazyflie':
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def freeze(self, frozen: bool) -> None:
        """Hold the vehicle's time (still answering CRTP) or let it run again from where it
        stopped: lets a test bring a whole graph up around a vehicle that starts airborne."""
        self._frozen = bool(frozen)

    def pause(self, seconds: float) -> None:
        """Stop answering for ``seconds`` of wall time (a link loss); the vehicle runs on."""
        self._paused_until = time.monotonic() + finite_scalar('seconds', seconds)

    @property
    def paused(self) -> bool:
        return time.monotonic() < self._paused_until

    def _run(self) -> None:
        t0_wall, t0_vehicle = time.monotonic(), self._backend.time_s()
        while not self._stop.is_set():
            if self._frozen:
                t0_wall, t0_vehicle = time.monotonic(), self._backend.time_s()
                target = t0_vehicle
            elif self._rtf > 0.0:
                target = t0_vehicle + (time.monotonic() - t0_wall) * self._rtf
            else:
                target = self._backend.time_s() + self._lockstep_s
            try:
                self._advance_to(target)
            except Exception:                       # keep answering; a backend bug is logged
                _log.exception('vehicle backend failed')
            self._receive(self._wait_s())

    def _advance_to(self, target: float) -> None:
        """Step the vehicle to ``target`` stopping at every log-block due time on the way, so
        a vehicle that fell behind the wall clock still samples each block on its period."""
        while True:
            due = self._services.log.next_due_s()
            self._backend.advance(target if due is None else min(target, due))
            if self._on_advance is not None:
                self._on_advance(self._backend.time_s())
            self._send_due_logs()
            if due is None or due > target or self._services.log.next_due_s() == due:
                return                              # done, or the vehicle could not get there

    def _wait_s(self) -> float:
        """Wall time until the next log packet is due (bounded to keep stepping)."""
        if self._rtf == 0.0:
            return 0.0
        due = self._services.log.next_due_s()
        horizon = 0.005 if due is None else (due - self._backend.time_s()) / self._rtf
        return min(max(horizon, 0.0), 0.005)

    def _send_due_logs(self) -> None:
        payloads = self._services.due_log_payloads()
        if self.paused or self._peer is None:
            return
        for payload in payloads:
            self._send(p.packet(p.Port.LOG, p.LogChannel.DATA, payload))

    def _send(self, datagram: bytes) -> None:
        try:
            self._sock.sendto(datagram, self._peer)
            self.stats.sent += 1
        except OSError as exc:                      # peer gone: keep serving others
            _log.debug('send to %s failed: %s', self._peer, exc)

    def _receive(self, timeout_s: float) -> None:
        ready, _, _ = select.select([self._sock], [], [], timeout_s)
        while ready:
            try:
                data, peer = self._sock.recvfrom(256)
            except (BlockingIOError, ConnectionError):
                return
            self._handle(data, peer)

    def _handle(self, data: bytes, peer) -> None:
        self.stats.received += 1
        if self.paused:
            self.stats.lost_while_paused += 1
            return
        if not 1 <= len(data) <= 1 + p.MAX_PAYLOAD:
            self.stats.malformed += 1
            return
        self._peer = peer
        try:
            replies = self._services.handle(data[0], data[1:])
        except Malformed as exc:
            self.stats.malformed += 1
            _log.debug('malformed packet %s: %s', data.hex(), exc)
            return
        except Unknown as exc:
            self.stats.unknown += 1
            _log.debug('unknown packet %s: %s', data.hex(), exc)
            return
        for reply in replies:
            self._send(reply)

