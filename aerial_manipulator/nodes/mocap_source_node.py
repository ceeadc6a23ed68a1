"""``mocap_source``: every rigid body of a motion-capture system as ``/<body>/mocap/pose``.

Reads the system through ``motioncapture`` (IMRCLab's libmotioncapture: ``vicon``,
``optitrack``, ``qualisys``, ``vrpn``, … and its ``mock``) on the threads of
:class:`~aerial_manipulator.lab.mocap_stream.MocapStream`, and publishes each tracked body
as PoseStamped on the absolute topic ``/<body>/mocap/pose`` (frame ``frame_id``, default
``world``; best-effort, a sensor stream): one namespace per vehicle, as the graph expects
(``mocap_node`` under ``-r __ns:=/cf1`` reads ``/cf1/mocap/pose``). Axes: ``axes``
(:mod:`~aerial_manipulator.lab.mocap_frames`: ``z_up`` as it is, ``y_up`` rotated into a
z-up world). Quaternions go out in ROS order (x, y, z, w).

Stamps: libmotioncapture's Python binding (1.1) gives no frame time, so a frame is stamped
with the node clock when it arrived (all bodies of a frame share that stamp).

Start-up: an unknown ``type``, a ``hostname`` that does not resolve or a system that does
not answer within ``connect_timeout_s`` → one line naming it on stderr, exit code 2. Once
connected, a lost connection (the client raised, or no frame for ``frame_timeout_s``) is
reconnected with back-off (``reconnect_backoff_s`` doubled up to ``reconnect_backoff_max_s``)
and never ends the node; ``/diagnostics`` says so (``value.mocap.*``, events
``mocap_lost``, ``mocap_connect_failed``, ``mocap_connected``), and each state change is
logged once.
"""
from __future__ import annotations

import ipaddress
import queue
import socket
from dataclasses import dataclass

from geometry_msgs.msg import PoseStamped

from aerial_manipulator.errors import ConfigError, InputError
from aerial_manipulator.lab.mocap_frames import AXES, Backoff, body_problem, parse_bodies, to_world
from aerial_manipulator.lab.mocap_stream import MocapStream
from aerial_manipulator.runtime import convert
from aerial_manipulator.runtime.common import SENSOR_QOS, GraphNode, main_for
from aerial_manipulator.runtime.params import NodeParams, param

NO_HOSTNAME = ('mock',)


@dataclass(frozen=True)
class MocapSourceParams(NodeParams):
    type: str = param('vicon', "libmotioncapture's system type: vicon, optitrack, qualisys, "
                      'vrpn, … or mock.', read_only=True)
    hostname: str = param('', 'Host (or host:port) of the motion-capture server; not used by '
                          'mock.', read_only=True)
    rigid_bodies: str = param('', "The mock's bodies, name(x,y,z,qw,qx,qy,qz) separated by "
                              "';' (libmotioncapture's option).", read_only=True)
    frequency: int = param(100, "The mock's frame rate, Hz (libmotioncapture's option, an "
                           'integer).', lo=1, hi=1000, read_only=True)
    options: str = param('', 'Further libmotioncapture options, key=value separated by commas.',
                         read_only=True)
    bodies: str = param('', 'Bodies to publish, separated by commas; empty = all.',
                        read_only=True)
    axes: str = param('z_up', 'Up axis of the system: z_up (as it is) or y_up (rotated to '
                      'z up).', choices=AXES, read_only=True)
    frame_id: str = param('world', 'header.frame_id of the poses.', read_only=True)
    connect_timeout_s: float = param(5.0, 'A connection not up by then has failed, s.',
                                     lo=0.1, hi=120.0, read_only=True)
    frame_timeout_s: float = param(1.0, 'No frame for this long: connection lost, s.',
                                   lo=0.05, hi=60.0, read_only=True)
    reconnect_backoff_s: float = param(0.5, 'First reconnect delay, doubled up to the max, s.',
                                       lo=0.01, hi=60.0, read_only=True)
    reconnect_backoff_max_s: float = param(5.0, 'Longest reconnect delay, s.', lo=0.01,
                                           hi=600.0, read_only=True)

    def check(self) -> str | None:
        if self.reconnect_backoff_max_s < self.reconnect_backoff_s:
            return 'reconnect_backoff_max_s must be >= reconnect_backoff_s'
        if self.type not in NO_HOSTNAME and not self.hostname:
            return f'hostname: required for type {self.type!r}'
        return None

    def connect_options(self) -> dict[str, str]:
        """The options handed to ``motioncapture.connect`` (every value a string)."""
        out = {'hostname': self.hostname}
        if self.type == 'mock':
            out.update(rigid_bodies=self.rigid_bodies, frequency=str(self.frequency))
        for item in filter(None, (s.strip() for s in self.options.split(','))):
            key, sep, value = item.partition('=')
            if not sep or not key.strip():
                raise ConfigError(f'options: {item!r} is not key=value')
            out[key.strip()] = value.strip()
        return out


def check_hostname(hostname: str, type_: str = '') -> None:
    """Refuse a host that does not resolve (``host`` or ``host:port``), naming it; the
    ``optitrack`` client parses its host as an IP address and takes no name."""
    if type_ == 'optitrack':
        try:
            ipaddress.ip_address(hostname)
        except ValueError:
            raise ConfigError(f'hostname {hostname!r}: the optitrack client takes an IP address '
                              '(e.g. 192.168.1.20), not a name or host:port (its command port '
                              'is the option port_command)') from None
        return
    host, _, port = hostname.rpartition(':') if hostname.count(':') == 1 else (hostname, '', '')
    if port and not port.isdigit():
        raise ConfigError(f'hostname {hostname!r}: port {port!r} is not a number')
    try:
        socket.getaddrinfo(host, None)
    except (socket.gaierror, UnicodeError) as exc:
        raise ConfigError(f'hostname {hostname!r}: does not resolve ({exc})') from None


class MocapSourceNode(GraphNode):
    """Publishes every rigid body of the mocap system (see module docstring)."""

    PARAMS = MocapSourceParams

    def __init__(self, *, context=None, name: str = 'mocap_source', **kw) -> None:
        super().__init__(name, context=context, **kw)
        prm = self.params
        self.bodies = parse_bodies(prm.bodies)
        options = prm.connect_options()
        if prm.type not in NO_HOSTNAME:
            check_hostname(prm.hostname, prm.type)
        self._pubs: dict[str, object] = {}
        self._frames: queue.Queue = queue.Queue(maxsize=64)
        self._wake = self.create_guard_condition(self.drain)
        self._state = ''
        self.stream = MocapStream(
            prm.type, options, self._on_frame, now_ns=self.now_ns,
            connect_timeout_s=prm.connect_timeout_s, frame_timeout_s=prm.frame_timeout_s,
            backoff=Backoff(prm.reconnect_backoff_s, prm.reconnect_backoff_max_s),
            notify=self._wake.trigger).start()
        why = self.stream.wait_first(prm.connect_timeout_s + 1.0)
        if why:
            self.stream.stop()
            where = f' at {prm.hostname!r}' if prm.hostname else ''
            raise ConfigError(f'type {prm.type!r}{where}: {why}')
        self.create_timer(0.5, self.update_diagnostics)

    def destroy_node(self) -> None:
        self.stream.stop()
        super().destroy_node()

    def _on_frame(self, stamp_ns: int, bodies: dict) -> None:
        """Worker thread: hand the frame over (the oldest goes if the executor is behind)."""
        try:
            self._frames.put_nowait((stamp_ns, bodies))
        except queue.Full:
            self._frames.get_nowait()
            self._frames.put_nowait((stamp_ns, bodies))
            self.diag.event('frames_dropped')
        self._wake.trigger()

    def drain(self) -> None:
        while not self.stream.events.empty():
            self.on_event(self.stream.events.get_nowait())
        while not self._frames.empty():
            self.publish_frame(*self._frames.get_nowait())

    def publish_frame(self, stamp_ns: int, bodies: dict) -> None:
        prm = self.params
        for name, (position, quat_wxyz) in bodies.items():
            if self.bodies and name not in self.bodies:
                continue
            pub = self._pubs.get(name) or self._publisher(name)
            if pub is None:
                continue
            try:
                p, q = to_world(position, quat_wxyz, prm.axes)
            except InputError as exc:
                self.rejected(name, 'invalid', str(exc))
                continue
            pub.publish(convert.pose_msg(stamp_ns, p, q, frame=prm.frame_id))

    def _publisher(self, name: str):
        problem = body_problem(name)
        if problem:
            self.diag.event('body_name_invalid')
            self.warn(problem)
            return None
        self._pubs[name] = self.create_publisher(PoseStamped, f'/{name}/mocap/pose', SENSOR_QOS)
        self.get_logger().info(f'publishing rigid body {name!r} on /{name}/mocap/pose')
        return self._pubs[name]

    def on_event(self, event) -> None:
        self.diag.event(f'mocap_{event.kind}')
        state = f'{event.kind}: {event.detail}'
        if state == self._state:
            return
        self._state = state
        if event.kind == 'connected':
            self.diag.warning = ''
            self.get_logger().info(f'connected to {event.detail}')
        elif event.kind == 'lost':
            self.diag.warning = f'mocap lost ({event.detail}); reconnecting'
            self.get_logger().warning(f'mocap connection lost: {event.detail}; reconnecting '
                                      'with back-off')
        else:
            self.diag.warning = f'mocap connect failed ({event.detail}); retrying'
            self.get_logger().warning(f'mocap reconnect failed: {event.detail}; retrying')

    def update_diagnostics(self) -> None:
        s = self.stream.status
        self.diag.values.update({
            'mocap.type': self.params.type, 'mocap.hostname': self.params.hostname,
            'mocap.state': s.state, 'mocap.connects': str(s.connects),
            'mocap.losses': str(s.losses), 'mocap.failed_attempts': str(s.failed_attempts),
            'mocap.frames': str(s.frames), 'mocap.last_error': s.last_error,
            'mocap.bodies': ','.join(sorted(self._pubs)) or 'none'})


main = main_for(MocapSourceNode, 'mocap_source')

if __name__ == '__main__':
    main()
