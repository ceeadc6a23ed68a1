"""Test hosts in Linux network namespaces: two "machines" joined by a veth cable.

What the two-host tests and the link benchmark stand on. :class:`TestHosts` creates, with
``ip netns`` and ``ip link``, network namespaces that act as separate hosts — each has its own
loopback and one Ethernet interface, and nothing else (no route to the outside, no other
interface) — and tears them down on exit, whatever happened:

* ``direct``: host ``a`` (10.231.N.1/24) ── veth ── host ``b`` (10.231.N.2/24);
* ``relayed``: host ``a`` ── veth ── namespace ``link`` ── veth ── host ``b``, both hosts in one
  /24; the ``link`` namespace has no address and forwards nothing by itself: a user-space
  layer-2 relay (:mod:`aerial_manipulator.harness.link_relay`) started there with
  :meth:`TestHosts.start_relay` carries every frame, adding delay, jitter and loss (what
  ``tc netem`` would do, for kernels without ``sch_netem``).

Traffic stays between the addresses given to these namespaces: they have no default route, and
the test's processes only ever address the peer. Names carry the creating process' id and a
counter (``am<pid>x<k>a``), so parallel runs do not collide; :func:`cleanup_stale` removes
namespaces of dead processes left by a killed run.

DDS across the link: :func:`dds_env` is the environment that makes rclpy (Fast DDS 2.14 under
``rmw_fastrtps_cpp``) talk over the veth only — UDPv4 transport (no shared memory, which would
bypass the link: ``/dev/shm`` is shared by all namespaces) and the discovery setting chosen.

Over 400 lines: creating, wiring and tearing down the namespaces, and the talk/listen probes run
inside them, share one set of names.
"""
from __future__ import annotations

import itertools
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

PREFIX = 'am'
_COUNTER = itertools.count()
#: The discovery settings :func:`dds_env` knows (see its docstring).
DISCOVERY = ('subnet', 'static_peers', 'discovery_server')


class NetnsError(RuntimeError):
    """A namespace or link could not be made; the message has the command and its output."""


def _ip(*args: str, netns: str | None = None) -> str:
    argv = ['ip', *(('-n', netns) if netns else ()), *args]
    res = subprocess.run(argv, capture_output=True, text=True)
    if res.returncode != 0:
        raise NetnsError(f'{" ".join(argv)}: {res.stderr.strip() or res.stdout.strip()}')
    return res.stdout


def unavailable_reason() -> str | None:
    """Why network namespaces cannot be used here, or None when they can (tries one)."""
    if not sys.platform.startswith('linux'):
        return 'network namespaces need Linux'
    if shutil.which('ip') is None:
        return "no 'ip' command (iproute2)"
    if os.geteuid() != 0:
        return 'creating network namespaces needs root (CAP_SYS_ADMIN)'
    name = f'{PREFIX}{os.getpid()}probe{next(_COUNTER)}'
    try:
        _ip('netns', 'add', name)
    except NetnsError as exc:
        return f'ip netns add refused: {exc}'
    try:
        _ip('link', 'add', 'p0', 'type', 'veth', 'peer', 'name', 'p1', netns=name)
    except NetnsError as exc:
        return f'veth pairs refused: {exc}'
    finally:
        subprocess.run(['ip', 'netns', 'del', name], capture_output=True)
    return None


def netem_unavailable_reason() -> str | None:
    """Why ``tc qdisc ... netem`` cannot be used here, or None when it can (tries it)."""
    if shutil.which('tc') is None:
        return "no 'tc' command"
    name = f'{PREFIX}{os.getpid()}tc{next(_COUNTER)}'
    try:
        _ip('netns', 'add', name)
        _ip('link', 'set', 'lo', 'up', netns=name)
        res = subprocess.run(['tc', '-n', name, 'qdisc', 'add', 'dev', 'lo', 'root', 'netem',
                              'delay', '1ms'], capture_output=True, text=True)
        if res.returncode != 0:
            return f'tc netem refused: {res.stderr.strip()}'
        return None
    finally:
        subprocess.run(['ip', 'netns', 'del', name], capture_output=True)


def cleanup_stale() -> list[str]:
    """Delete namespaces named by this module whose creating process is gone; their names."""
    out = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
    gone = []
    for line in out.splitlines():
        name = line.split()[0] if line.split() else ''
        if not name.startswith(PREFIX):
            continue
        digits = ''.join(itertools.takewhile(str.isdigit, name[len(PREFIX):]))
        if digits and not Path(f'/proc/{digits}').exists():
            subprocess.run(['ip', 'netns', 'del', name], capture_output=True)
            gone.append(name)
    return gone


@dataclass(frozen=True)
class Host:
    """One namespace acting as a host: its name, interface and IPv4 address."""

    netns: str
    interface: str
    address: str

    def command(self, argv: Sequence[str]) -> list[str]:
        """``argv`` wrapped to run inside this host (``ip netns exec``)."""
        return ['ip', 'netns', 'exec', self.netns, *argv]

    def interface_counters(self) -> dict[str, int]:
        """rx/tx packets and bytes of this host's link interface (from ``ip -s``)."""
        stats = Path('/sys/class/net')  # read inside the namespace: sysfs is per netns
        res = subprocess.run(self.command(['sh', '-c', ' '.join(
            f'cat {stats}/{self.interface}/statistics/{k};' for k in COUNTERS)]),
            capture_output=True, text=True, check=True)
        return dict(zip(COUNTERS, (int(v) for v in res.stdout.split())))


COUNTERS = ('rx_packets', 'tx_packets', 'rx_bytes', 'tx_bytes')


class TestHosts:
    """Two namespaced hosts ``a`` and ``b`` joined directly or through a relay namespace.

    Parameters
    ----------
    relayed : bool, keyword-only
        Put a ``link`` namespace between the hosts (for :meth:`start_relay`).
    subnet : int, keyword-only
        Third octet N of 10.231.N.0/24; default from the process id (0–255).
    """

    __test__ = False   # not a pytest class

    def __init__(self, *, relayed: bool = False, subnet: int | None = None) -> None:
        k = next(_COUNTER)
        self.tag = f'{PREFIX}{os.getpid()}x{k}'
        self.relayed = relayed
        n = (os.getpid() + 17 * k) % 250 + 1 if subnet is None else int(subnet)
        if not 0 <= n <= 255:
            raise ValueError(f'subnet must be in 0..255, got {subnet!r}')
        self.a = Host(f'{self.tag}a', 'eth0', f'10.231.{n}.1')
        self.b = Host(f'{self.tag}b', 'eth0', f'10.231.{n}.2')
        self.link_ns = f'{self.tag}l' if relayed else None
        self._made: list[str] = []
        self._procs: list[subprocess.Popen] = []

    # ------------------------------------------------------------------ set-up
    def __enter__(self) -> 'TestHosts':
        try:
            self._create()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _create(self) -> None:
        for ns in (self.a.netns, self.b.netns, self.link_ns):
            if ns:
                _ip('netns', 'add', ns)
                self._made.append(ns)
                _ip('link', 'set', 'lo', 'up', netns=ns)
        if self.link_ns is None:
            _ip('link', 'add', 'eth0', 'netns', self.a.netns, 'type', 'veth',
                'peer', 'name', 'eth0', 'netns', self.b.netns, netns=self.a.netns)
        else:
            for host, side in ((self.a, 'la'), (self.b, 'lb')):
                _ip('link', 'add', side, 'type', 'veth', 'peer', 'name', 'eth0',
                    'netns', host.netns, netns=self.link_ns)
                _ip('link', 'set', side, 'promisc', 'on', 'up', netns=self.link_ns)
            _sysctl(self.link_ns, 'net.ipv6.conf.all.disable_ipv6', '1')
        for host in (self.a, self.b):
            _ip('addr', 'add', f'{host.address}/24', 'dev', 'eth0', netns=host.netns)
            _ip('link', 'set', 'eth0', 'up', netns=host.netns)
            # Multicast (DDS' SPDP, 239.255.0.1) leaves by the link: without a route for it a
            # host with no default route cannot send it at all ("Network is unreachable").
            _ip('route', 'add', '224.0.0.0/4', 'dev', 'eth0', netns=host.netns)

    def close(self) -> None:
        """Stop what runs in the namespaces, then delete them (their links go with them).

        Processes started here get SIGINT (a worker's clean shutdown stops its own children),
        then SIGTERM, then SIGKILL; anything still inside a namespace after that — a child of
        one of them — is sent SIGKILL by pid (``ip netns pids``) before the namespace goes.
        """
        for sig, grace in ((signal.SIGINT, 8.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            running = [p for p in self._procs if p.poll() is None]
            for p in running:
                p.send_signal(sig)
            deadline = time.monotonic() + grace
            for p in running:
                try:
                    p.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        self._procs.clear()
        for ns in reversed(self._made):
            pids = subprocess.run(['ip', 'netns', 'pids', ns], capture_output=True,
                                  text=True).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)
        self._made.clear()

    # ------------------------------------------------------------------ use
    def host(self, name: str) -> Host:
        """Host ``'a'`` or ``'b'``."""
        if name not in ('a', 'b'):
            raise ValueError(f"host must be 'a' or 'b', got {name!r}")
        return self.a if name == 'a' else self.b

    def popen(self, host: str, argv: Sequence[str], *, env: Mapping[str, str] | None = None,
              **kw) -> subprocess.Popen:
        """Start ``argv`` inside ``host``; stopped by :meth:`close` if still running."""
        p = subprocess.Popen(self.host(host).command(argv), env=dict(env or os.environ), **kw)
        self._procs.append(p)
        return p

    def run(self, host: str, argv: Sequence[str], *, timeout_s: float = 60.0,
            env: Mapping[str, str] | None = None) -> subprocess.CompletedProcess:
        """Run ``argv`` inside ``host`` to completion; output captured as text."""
        return subprocess.run(self.host(host).command(argv), env=dict(env or os.environ),
                              capture_output=True, text=True, timeout=timeout_s)

    def start_relay(self, *, delay_ms: float = 0.0, jitter_ms: float = 0.0,
                    loss: float = 0.0, seed: int = 0, stats_path: str | os.PathLike,
                    log_path: str | os.PathLike | None = None) -> subprocess.Popen:
        """Start the layer-2 relay in the ``link`` namespace; wait until it forwards."""
        if self.link_ns is None:
            raise NetnsError('start_relay needs TestHosts(relayed=True)')
        argv = ['ip', 'netns', 'exec', self.link_ns, sys.executable, '-m',
                'aerial_manipulator.harness.link_relay', '--a', 'la', '--b', 'lb',
                '--delay-ms', repr(float(delay_ms)), '--jitter-ms', repr(float(jitter_ms)),
                '--loss', repr(float(loss)), '--seed', str(int(seed)),
                '--stats', str(stats_path)]
        log = open(log_path or os.devnull, 'wb')  # noqa: SIM115 - the child's
        try:
            p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
        finally:
            log.close()
        self._procs.append(p)
        deadline = time.monotonic() + 10.0
        while not Path(stats_path).exists():
            if p.poll() is not None or time.monotonic() > deadline:
                raise NetnsError(f'link relay did not start (exit {p.poll()}); log {log_path}')
            time.sleep(0.02)
        return p

    def udp_round_trip_s(self, *, port: int = 47999, timeout_s: float = 5.0) -> float:
        """UDP from ``a`` to ``b`` and back: the first round trip that succeeds, in s.

        The connectivity check (there is no ``ping`` here): an echo server in ``b``, a client
        in ``a``, both plain Python sockets bound to the hosts' own addresses. The client
        resends every 0.25 s until an echo comes (a lossy link may drop a try, or the ARP
        exchange before it), for ``timeout_s`` at most.
        """
        echo = ('import socket;s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM);'
                f's.bind(("{self.b.address}",{port}));print("up",flush=True);'
                f's.settimeout({timeout_s + 2})\nwhile True:\n d,a=s.recvfrom(64);s.sendto(d,a)')
        server = self.popen('b', [sys.executable, '-c', echo], stdout=subprocess.PIPE)
        server.stdout.readline()
        client = ('import socket,time;s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM);'
                  f's.bind(("{self.a.address}",0));s.settimeout(0.25)\n'
                  f'for _ in range({max(1, int(timeout_s / 0.25))}):\n t=time.perf_counter()\n'
                  f' s.sendto(b"x",("{self.b.address}",{port}))\n'
                  ' try: s.recvfrom(64)\n except OSError: continue\n'
                  ' print(time.perf_counter()-t);break\nelse: raise SystemExit("no echo")')
        try:
            res = self.run('a', [sys.executable, '-c', client], timeout_s=timeout_s + 10)
        finally:
            server.kill()
            server.wait()
        if res.returncode != 0:
            raise NetnsError(f'no UDP echo from {self.b.address}: {res.stderr.strip()}')
        return float(res.stdout.strip())

    def udp_burst(self, *, n: int, spacing_s: float = 0.001, port: int = 47998,
                  timeout_s: float = 1.0) -> list[tuple[int, float]]:
        """Send ``n`` numbered datagrams from ``a`` to ``b``; (seq, one-way delay s) received.

        One-way delay from ``CLOCK_MONOTONIC``, which all namespaces share (one kernel).
        """
        recv = ('import socket,time;s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM);'
                f's.bind(("{self.b.address}",{port}));print("up",flush=True);'
                f's.settimeout({timeout_s})\nwhile True:\n try: d=s.recv(64)\n'
                ' except OSError: break\n q,t=d.split();'
                'print(int(q),time.monotonic()-float(t),flush=True)')
        server = self.popen('b', [sys.executable, '-c', recv], stdout=subprocess.PIPE, text=True)
        server.stdout.readline()
        send = ('import socket,time;s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM);'
                f's.bind(("{self.a.address}",0))\nfor i in range({int(n)}):\n'
                f' s.sendto(f"{{i}} {{time.monotonic():.9f}}".encode(),("{self.b.address}",{port}))'
                f';time.sleep({spacing_s})')
        self.run('a', [sys.executable, '-c', send], timeout_s=n * spacing_s * 5 + 30)
        out, _ = server.communicate(timeout=n * spacing_s * 5 + 30)
        return [(int(q), float(d)) for q, d in (ln.split() for ln in out.splitlines())]


def _sysctl(netns: str, key: str, value: str) -> None:
    subprocess.run(['ip', 'netns', 'exec', netns, 'sysctl', '-q', '-w', f'{key}={value}'],
                   capture_output=True)


def dds_env(base: Mapping[str, str], *, discovery: str, peer: str | None = None,
            server: str | None = None, domain_id: int | None = None) -> dict[str, str]:
    """Environment for a ROS 2 process on one test host, DDS over the veth only.

    Parameters
    ----------
    base : mapping
        The environment to start from (e.g. ``os.environ``).
    discovery : {'subnet', 'static_peers', 'discovery_server'}
        ``subnet``: ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` — SPDP multicast on the link.
        ``static_peers``: ``ROS_STATIC_PEERS=<peer>`` with the range ``LOCALHOST``, i.e. no
        multicast at all, unicast discovery to the named peer address only.
        ``discovery_server``: ``ROS_DISCOVERY_SERVER=<server>:11811`` (a ``fast-discovery-server``
        process on one host) — Fast DDS' client mode.
    peer, server : str
        The other host's address (static_peers) / the server's address (discovery_server).
    domain_id : int, optional
        ``ROS_DOMAIN_ID`` to set.

    Every setting uses ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: with Fast DDS' default transports
    two participants on one kernel talk over shared memory — which crosses network
    namespaces — and the veth would carry only discovery.
    """
    if discovery not in DISCOVERY:
        raise ValueError(f'discovery must be one of {list(DISCOVERY)}, got {discovery!r}')
    env = {k: v for k, v in base.items()
           if k not in ('ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER', 'ROS_AUTOMATIC_DISCOVERY_RANGE',
                        'FASTRTPS_DEFAULT_PROFILES_FILE', 'ROS_LOCALHOST_ONLY')}
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
    env['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
    env['PYTHONUNBUFFERED'] = '1'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    if discovery == 'subnet':
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    elif discovery == 'static_peers':
        if not peer:
            raise ValueError('static_peers needs peer=<address of the other host>')
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env['ROS_STATIC_PEERS'] = peer
    else:
        if not server:
            raise ValueError('discovery_server needs server=<address of the server host>')
        env['ROS_DISCOVERY_SERVER'] = f'{server}:11811'
    return env



# ---------------------------------------------------------------------- DDS probe processes
def _probe_talker(topic: str, rate_hz: float) -> int:
    """Publish std_msgs/String ``"<seq> <CLOCK_MONOTONIC s>"`` at ``rate_hz`` until killed."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import String
    from aerial_manipulator.dds import apply_dds_defaults
    apply_dds_defaults()
    rclpy.init()
    node = rclpy.create_node('probe_talker')
    pub = node.create_publisher(String, topic, 10)
    seq = itertools.count()
    node.create_timer(1.0 / rate_hz, lambda: pub.publish(
        String(data=f'{next(seq)} {time.monotonic():.9f}')))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


def _probe_listener(topic: str, count: int, timeout_s: float) -> int:
    """Receive ``count`` messages; print JSON: first-message time s, count, one-way latency."""
    import json

    import rclpy
    from std_msgs.msg import String
    from aerial_manipulator.dds import apply_dds_defaults
    apply_dds_defaults()
    rclpy.init()
    node = rclpy.create_node('probe_listener')
    t0 = time.monotonic()
    got: list[tuple[float, float]] = []   # (arrival, one-way latency) s
    node.create_subscription(String, topic, lambda m: got.append(
        (time.monotonic() - t0, time.monotonic() - float(m.data.split()[1]))), 10)
    while len(got) < count and time.monotonic() - t0 < timeout_s:
        rclpy.spin_once(node, timeout_sec=0.05)
    lat = sorted(g[1] for g in got)
    print(json.dumps({'received': len(got), 'first_s': got[0][0] if got else None,
                      'latency_median_s': lat[len(lat) // 2] if lat else None}), flush=True)
    return 0 if len(got) >= count else 1


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m aerial_manipulator.harness.netns talk TOPIC RATE | listen TOPIC N TIMEOUT``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ['talk'] and len(args) == 3:
        return _probe_talker(args[1], float(args[2]))
    if args[:1] == ['listen'] and len(args) == 4:
        return _probe_listener(args[1], int(args[2]), float(args[3]))
    print(main.__doc__, file=sys.stderr)
    return 2


if __name__ == '__main__':
    raise SystemExit(main())
