"""The bridge's cflib side: connect, log, send, and reconnect after a link loss.

:class:`CrazyflieLink` owns one ``cflib.crazyflie.Crazyflie`` per connection attempt on its
own manager thread. cflib calls back on its threads; every callback here only puts an item
on a queue (:attr:`CrazyflieLink.samples`, :attr:`~CrazyflieLink.events`,
:attr:`~CrazyflieLink.app_packets`) or sets a flag, so the ROS node drains them on its own
thread. Sends are thread-safe (cflib serialises them) and return False while disconnected.

Link loss is declared when cflib reports it or when nothing arrived for ``link_timeout_s``
(UDP and radio links can go silent without an error: a log stream at 100 Hz and cflib's
10 Hz ping make silence unambiguous). The manager then tears the connection down *without*
cflib's ``close_link`` zero-thrust setpoint (that would stop the motors of a vehicle whose
link only stalled) and reconnects with exponential backoff, downloading the TOCs from the
cache directory when their CRC matches.

Over 400 lines: the connection's life (connect, TOCs, log blocks, the vehicle check, loss and
reconnection) shares one manager thread's state; split, it would be passed between modules.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field

from aerial_manipulator.crazyflie import protocol as p
from aerial_manipulator.crazyflie.log_plan import BlockPlan

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LogSample:
    """One log packet: block name, values per group key, vehicle time ms, wall receive time."""

    block: str
    values: dict
    vehicle_ms: int
    received_wall_s: float


@dataclass(frozen=True)
class LinkEvent:
    """'connected', 'lost' or 'connect_failed', with a human-readable detail."""

    kind: str
    detail: str = ''


@dataclass
class LinkStatus:
    """Counters of a :class:`CrazyflieLink` (written by its threads, read by anyone)."""

    state: str = 'disconnected'
    connects: int = 0
    losses: int = 0
    failed_attempts: int = 0
    last_error: str = ''
    samples_dropped: int = 0
    thrust_lock: str = 'not yet connected'
    block_samples: dict = field(default_factory=dict)


class CrazyflieLink:
    """A self-reconnecting cflib connection to ``uri`` with the log blocks of ``plan``.

    Parameters
    ----------
    uri : str
        ``radio://…``, ``usb://…`` or ``udp://host:port``.
    plan : list of BlockPlan
        Log blocks to create and start on every connection.
    cache_dir : str or None
        cflib's TOC cache (read-write), or None for no cache.
    link_timeout_s, connect_timeout_s : float
        Silence that counts as a lost link; time allowed for TOCs on connect, s.
    backoff_initial_s, backoff_max_s : float
        Reconnect delays: doubled after every failed attempt up to the maximum, s.
    notify : callable, optional
        Called (no arguments, from cflib's or the manager's thread) after anything is queued,
        e.g. a ROS guard condition's ``trigger`` so the node drains at once.
    check_vehicle : callable, optional
        ``check_vehicle(cf) -> str`` once the TOCs are in, before logging starts: a non-empty
        answer (e.g. :func:`~.link_status.app_version_problem`) fails the attempt with it.
    """

    def __init__(self, uri: str, plan: list[BlockPlan], *, cache_dir: str | None = None,
                 link_timeout_s: float = 0.5, connect_timeout_s: float = 30.0,
                 backoff_initial_s: float = 0.2, backoff_max_s: float = 2.0,
                 notify=None, check_vehicle=None) -> None:
        import cflib.crtp
        cflib.crtp.init_drivers()
        self.uri = uri
        self._plan = list(plan)
        self._cache_dir = cache_dir
        self._link_timeout_s = link_timeout_s
        self._connect_timeout_s = connect_timeout_s
        self._backoff = (backoff_initial_s, backoff_max_s)
        self.samples: queue.Queue[LogSample] = queue.Queue(maxsize=4000)
        self.events: queue.Queue[LinkEvent] = queue.Queue()
        self.app_packets: queue.Queue[tuple[float, bytes]] = queue.Queue(maxsize=1000)
        self.status = LinkStatus()
        self._cf = None
        self._connected = threading.Event()
        self._lost = threading.Event()
        self._stop = threading.Event()
        self._last_rx = 0.0
        self._arm_reply: tuple[bool, bool] | None = None
        self._arm_event = threading.Event()
        self._bits: int | None = None
        self._bits_event = threading.Event()
        self._thread: threading.Thread | None = None
        self._notify = notify or (lambda: None)
        self._unlocked = False
        self._check_vehicle = check_vehicle

    def _event(self, kind: str, detail: str = '') -> None:
        self.events.put(LinkEvent(kind, detail))
        self._notify()

    # --- lifecycle ----------------------------------------------------------------------
    def start(self) -> 'CrazyflieLink':
        self._thread = threading.Thread(target=self._manage, name='CrazyflieLink', daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Disconnect (cleanly: cflib's close sends its zero setpoint) and end the thread."""
        self._stop.set()
        self._lost.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    def _manage(self) -> None:
        delay = self._backoff[0]
        while not self._stop.is_set():
            if not self._connect_once():
                self.status.failed_attempts += 1
                self._stop.wait(delay)
                delay = min(2.0 * delay, self._backoff[1])
                continue
            delay = self._backoff[0]
            reason = self._monitor()
            self._teardown(clean=self._stop.is_set())
            if not self._stop.is_set():
                self.status.losses += 1
                self.status.last_error = reason
                self._event('lost', reason)
                _log.warning('link to %s lost: %s', self.uri, reason)

    def _monitor(self) -> str:
        while not self._stop.is_set():
            if self._lost.wait(0.05):
                return self.status.last_error or 'cflib reported the link lost'
            silence = time.monotonic() - self._last_rx
            if silence > self._link_timeout_s:
                return f'nothing received for {silence:.2f} s'
        return 'stopped'

    def _connect_once(self) -> bool:
        from cflib.crazyflie import Crazyflie
        self.status.state = 'connecting'
        self._lost.clear()
        ready, failure = threading.Event(), []
        cf = Crazyflie(rw_cache=self._cache_dir)
        cf.connected.add_callback(lambda uri: ready.set())
        cf.connection_failed.add_callback(lambda uri, msg: (failure.append(msg), ready.set()))
        # bound to this connection: a previous one still closing must not touch this one
        cf.connection_lost.add_callback(lambda uri, msg: self._on_lost(cf, msg))
        cf.packet_received.add_callback(lambda pk: self._on_packet(cf))
        cf.appchannel.packet_received.add_callback(self._on_app_packet)
        cf.add_port_callback(p.Port.SUPERVISOR, self._on_supervisor)
        cf.add_port_callback(p.Port.PLATFORM, self._on_platform)
        self._cf = cf
        self._last_rx = time.monotonic()
        cf.open_link(self.uri)
        why = self._wait_connected(ready, failure)
        if why:
            self.status.last_error = why.splitlines()[0] if why else 'connect failed'
            self._event('connect_failed', self.status.last_error)
            self._teardown(clean=False)
            return False
        problem = self._check_vehicle(cf) if self._check_vehicle is not None else ''
        if problem:
            self.status.last_error = problem
            self._event('connect_failed', problem)
            self._teardown(clean=False)
            return False
        try:
            self._start_logging(cf)
        except (KeyError, AttributeError) as exc:    # a variable missing from this vehicle
            self.status.last_error = f'log setup failed: {exc}'
            self._event('connect_failed', self.status.last_error)
            self._teardown(clean=False)
            self._stop.wait(self._backoff[1])
            return False
        self._release_thrust_lock(cf)
        self._connected.set()
        self.status.state = 'connected'
        self.status.connects += 1
        self._event('connected', self.uri)
        return True

    def _release_thrust_lock(self, cf) -> None:
        """The legacy commander's thrust-lock release (a zero setpoint), on the first connect
        only and only to a vehicle whose supervisor answers that it is not flying.

        The zero setpoint is a real thrust command: the firmware's controller zeroes the
        motors on it, so sent to a flying vehicle (a bridge restarted mid-flight, a vehicle
        that starts airborne in the simulator) it cuts the thrust until the next position
        setpoint. Position setpoints (the generic commander) are not thrust-locked, so
        skipping the release when the state is unknown (no answer, pre-supervisor firmware)
        loses nothing the bridge sends.
        """
        if self._unlocked:
            return
        bits = self._supervisor_bits(cf)
        self.status.thrust_lock = ('unknown: not released' if bits is None else
                                   'flying: not released' if bits >> p.SupervisorBit.IS_FLYING & 1
                                   else 'released')
        if self.status.thrust_lock == 'released':
            cf.commander.send_setpoint(0, 0, 0, 0)
        self._unlocked = True

    def _supervisor_bits(self, cf, timeout_s: float = 0.5) -> int | None:
        """The supervisor's state bitfield (protocol.SupervisorBit), or None without answer."""
        from cflib.crtp.crtpstack import CRTPPacket
        self._bits_event.clear()
        pk = CRTPPacket()
        pk.set_header(p.Port.SUPERVISOR, p.SupervisorChannel.INFO)
        pk.data = bytes((p.SupervisorCommand.GET_STATE_BITFIELD,))
        cf.send_packet(pk)
        return self._bits if self._bits_event.wait(timeout_s) else None

    def _wait_connected(self, ready: threading.Event, failure: list) -> str:
        """'' once the TOCs are in; else why not (failure, silence, timeout or stop).

        TOC download is a stream of request/answer pairs, so silence longer than the link
        timeout means a lost request (UDP has no resend): fail fast, retry.
        """
        start = time.monotonic()
        while not ready.wait(0.02):
            now = time.monotonic()
            if self._stop.is_set():
                return 'stopped'
            if now - self._last_rx > self._link_timeout_s:
                return f'no answer for {now - self._last_rx:.1f} s while connecting'
            if now - start > self._connect_timeout_s:
                return f'no TOC within {self._connect_timeout_s} s'
        return failure[0] if failure else ''

    def _start_logging(self, cf) -> None:
        """Create and start the plan's blocks, then restart them in one burst.

        The firmware starts a block's timer when its START arrives; cflib sends each START
        after that block's create answer, so the blocks' phases would spread over several
        round trips. Restarting all of them back-to-back aligns them (within the burst's
        duration), so samples of one tick carry (nearly) one vehicle timestamp.
        """
        from cflib.crazyflie.log import LogConfig
        confs = []
        for block in self._present_blocks(cf):
            conf = LogConfig(block.name, block.period_ms)
            for name, fetch in block.variables:
                conf.add_variable(name, fetch)
            conf.data_received_cb.add_callback(self._make_log_cb(block))
            cf.log.add_config(conf)
            conf.start()
            confs.append(conf)
        deadline = time.monotonic() + 2.0
        while not all(c.started for c in confs) and time.monotonic() < deadline:
            time.sleep(0.005)
        for conf in confs:
            conf.start()                            # already added: a bare START (re-phase)

    def _present_blocks(self, cf) -> list:
        """The plan's blocks, less a slow block none of whose variables this vehicle has
        (the battery on a firmware without ``pm``, as the SITL build): an event says so. A
        fast variable missing still fails the connection (KeyError from cflib)."""
        toc = cf.log.toc
        blocks = []
        for block in self._plan:
            if block.name.startswith('slow') and all(
                    toc.get_element_by_complete_name(n) is None for n, _ in block.variables):
                self._event('log_block_skipped', f'{block.name}: the vehicle has none of '
                            f'{[n for n, _ in block.variables]}')
                continue
            blocks.append(block)
        return blocks

    def _teardown(self, *, clean: bool) -> None:
        self._connected.clear()
        self.status.state = 'disconnected'
        cf, self._cf = self._cf, None
        if cf is None:
            return
        if clean:
            self._close(cf, None)
            return
        link, cf.link = cf.link, None               # skip close_link's zero-thrust setpoint
        # A dead link's driver takes up to its 1 s receive timeout to stop: close it in the
        # background so the next connection attempt starts at once (a new socket).
        threading.Thread(target=self._close, args=(cf, link), daemon=True,
                         name='CrazyflieLinkTeardown').start()

    @staticmethod
    def _close(cf, link) -> None:
        try:
            if link is not None:
                link.close()
            cf.close_link()
        except Exception as exc:                    # cflib teardown of a dead link
            _log.debug('close_link: %s', exc)

    # --- cflib callbacks (cflib threads: queue or flag only) ----------------------------
    def _on_lost(self, cf, msg) -> None:
        if cf is self._cf:
            self.status.last_error = str(msg).splitlines()[0] if msg else 'link lost'
            self._lost.set()

    def _on_packet(self, cf) -> None:
        if cf is self._cf:
            self._last_rx = time.monotonic()

    def _on_app_packet(self, data) -> None:
        try:
            self.app_packets.put_nowait((time.monotonic(), bytes(data)))
            self._notify()
        except queue.Full:
            pass

    def _on_supervisor(self, pk) -> None:
        d, c = pk.data, p.SupervisorCommand
        if len(d) >= 3 and d[0] == (c.RESPONSE | c.ARM):
            self._arm_reply = (bool(d[1]), bool(d[2]))
            self._arm_event.set()
        elif len(d) >= 3 and d[0] == (c.RESPONSE | c.GET_STATE_BITFIELD):
            self._bits = int.from_bytes(bytes(d[1:3]), 'little')
            self._bits_event.set()

    def _on_platform(self, pk) -> None:
        """The legacy arming answer (protocol < 12), platform command channel: upstream's
        ``[REQUEST_ARMING, success, armed]``; the SITL fork echoes the 2-byte request
        unprocessed (its supervisor arms by itself, ``supervisor.info`` says armed), read
        as accepted with the requested state."""
        d = pk.data
        if pk.channel != p.PlatformChannel.COMMAND or not d or d[0] != \
                p.PlatformCommand.REQUEST_ARMING:
            return
        if len(d) >= 3:
            self._arm_reply = (bool(d[1]), bool(d[2]))
        elif len(d) == 2:
            self._arm_reply = (True, bool(d[1]))
        else:
            return
        self._arm_event.set()

    def _make_log_cb(self, block: BlockPlan):
        def on_data(timestamp, data, conf) -> None:
            values = {g.key: tuple(data[v] for v in g.variables) for g in block.groups}
            counts = self.status.block_samples
            counts[block.name] = counts.get(block.name, 0) + 1
            try:
                self.samples.put_nowait(LogSample(block.name, values, int(timestamp),
                                                  time.monotonic()))
                self._notify()
            except queue.Full:
                self.status.samples_dropped += 1
        return on_data

    # --- sends (any thread) -------------------------------------------------------------
    def _with_cf(self, action) -> bool:
        cf = self._cf
        if cf is None or not self._connected.is_set():
            return False
        try:
            action(cf)
            return True
        except Exception as exc:                    # the link died under us
            _log.debug('send failed: %s', exc)
            return False

    def send_position_setpoint(self, x: float, y: float, z: float, yaw_deg: float) -> bool:
        """Position setpoint, world frame m, yaw in degrees (cflib's unit)."""
        return self._with_cf(lambda cf: cf.commander.send_position_setpoint(x, y, z, yaw_deg))

    def send_notify_setpoint_stop(self) -> bool:
        """Hand setpoint priority back to the firmware (its supervisor then levels and lands)."""
        return self._with_cf(lambda cf: cf.commander.send_notify_setpoint_stop())

    def send_extpose(self, position, quat_xyzw) -> bool:
        """External pose: position m world, quaternion (x, y, z, w)."""
        x, y, z = (float(v) for v in position)
        qx, qy, qz, qw = (float(v) for v in quat_xyzw)
        return self._with_cf(lambda cf: cf.extpos.send_extpose(x, y, z, qx, qy, qz, qw))

    def send_app_packet(self, data: bytes) -> bool:
        return self._with_cf(lambda cf: cf.appchannel.send_packet(data))

    def emergency_stop(self) -> bool:
        return self._with_cf(lambda cf: cf.supervisor.send_emergency_stop())

    @property
    def arm_reply(self) -> tuple[bool, bool] | None:
        """The supervisor's last answer to an arming request: (accepted, armed), or None."""
        return self._arm_reply

    def request_arming_nowait(self, arm: bool) -> bool:
        """Send an arming request without waiting; the answer lands in :attr:`arm_reply`."""
        self._arm_event.clear()
        self._arm_reply = None
        return self._with_cf(lambda cf: cf.supervisor.send_arming_request(bool(arm)))

    def request_arming(self, arm: bool, *, timeout_s: float = 1.0) -> tuple[bool, bool] | None:
        """Arm/disarm through the supervisor; (accepted, armed) or None without an answer."""
        if not self.request_arming_nowait(arm):
            return None
        return self._arm_reply if self._arm_event.wait(timeout_s) else None
