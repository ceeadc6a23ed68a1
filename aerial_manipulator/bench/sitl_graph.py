"""Benchmark phase: the SITL hub's real-time factor with the ground graph running, CPU per
process.

    python -m aerial_manipulator.bench.sitl --graph [--seconds N] [--rtf 0.5] [--l1-unapplied]
        [--log-dir DIR]

Every part runs as its own process, as on a ground station (:mod:`~aerial_manipulator.
harness.procs`): ``virtual_crazyflie -p firmware:=sitl`` with the vehicle app (the hub, its
``/clock``, and the cf2 firmware as its child), ``bridge_node`` on its URI, and the ground
graph of :mod:`~aerial_manipulator.harness.bridge_graph` with the package's
``config/graph.yaml`` (feedforward ``full``; ``l1_node`` with its filter at
:data:`L1_FILTER_RAD_S`, the bandwidth for the graph behind the bridge). This process is the
ground station: it arms through the bridge's ``arm`` service, holds ``cmd/pose`` at 1 m (and
the arm at rest on ``arm/command``) at :data:`COMMAND_RATE_HZ`, waits for the take-off, starts
``feedforward_node`` and ``l1_node`` at hover (on the ground, the ground reaction is a moment
L1 would integrate), settles, and then measures ``--seconds`` of hover. ``--l1-unapplied``:
l1_node runs but its output does not reach the vehicle (at real time L1 behind the bridge can
set the hover oscillating, docs/sitl.md; the graph's load is the same).

Per 1 s window of wall time: the hub's real-time factor (its step count, read from the
shared clock page the firmware's tick follows, × the step length, per wall second: no
``/clock`` subscription of its own to load the host), and the CPU share of one core of every
process (``/proc/<pid>/stat`` utime + stime per wall second) — this driver too. Printed per
window, then median and p5 of the RTF, the median and max CPU per process, the hub's
resyncs (stalls whose lag it dropped, from its ``/diagnostics``), the vehicle's height and
largest |pitch| per window (``sim/ground_truth``) and the first window that lost the hover
(:data:`LOST_PITCH_DEG`, :data:`LOST_HEIGHT_M`), the host's busy share before the start and
during the run (other work = the host less ours), and the load average before and after.
"""
from __future__ import annotations

import math
import os
import statistics
import struct
import tempfile
import time
from pathlib import Path

from aerial_manipulator.bench.sitl import cpu_s, p5

#: l1_node's C(s) bandwidth behind the bridge, rad/s (docs/sitl.md: the default is unstable
#: there without a payload).
L1_FILTER_RAD_S = 30.0
#: Rate of this driver's cmd/pose and arm/command, Hz (the bridge resends setpoints at 20).
COMMAND_RATE_HZ = 50.0
#: The hold point, m (world, z up).
HOLD = (0.0, 0.0, 1.0)
#: Where ``--l1-unapplied`` remaps l1_node's output: the node runs in full (its inputs,
#: predictor, filter and publishing), the bridge does not add it to the vehicle's torque.
L1_UNAPPLIED_TOPIC = 'bench/l1_unapplied'
#: A window with a larger |pitch| (deg) or a lower height (m) has lost the hover.
LOST_PITCH_DEG, LOST_HEIGHT_M = 60.0, 0.3
#: Simulated seconds of hover after the augmentation nodes are up, before the window.
SETTLE_S = 2.0


def host_busy_s() -> float:
    """CPU seconds the whole host has been busy (all CPUs, /proc/stat: all but idle and
    iowait), for the share other work takes during a run."""
    fields = Path('/proc/stat').read_text().split('\n', 1)[0].split()[1:]
    ticks = [int(f) for f in fields[:8]]
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf('SC_CLK_TCK')


class _Hub:
    """The virtual Crazyflie's hub seen from outside: its latest /diagnostics values, and
    its step count from the firmware's clock page."""

    def __init__(self) -> None:
        self.values: dict[str, str] = {}
        self._page: Path | None = None

    def on_diagnostics(self, msg) -> None:
        for st in msg.status:
            if st.name.endswith('/virtual_crazyflie'):
                self.values = {kv.key: kv.value for kv in st.values}

    def value(self, key: str, default: str = '') -> str:
        return self.values.get(f'value.{key}', default)

    def firmware_pid(self) -> int | None:
        pid = self.value('firmware.pid')
        return int(pid) if pid.isdigit() else None

    def steps(self) -> int:
        """The hub's step count (uint32 at the start of the page the firmware maps)."""
        if self._page is None:
            from aerial_manipulator.crazyflie.sitl_build import SIM_CLOCK_ENV
            env = Path(f'/proc/{self.firmware_pid()}/environ').read_bytes().split(b'\0')
            key = SIM_CLOCK_ENV.encode() + b'='
            self._page = Path(next(e[len(key):] for e in env if e.startswith(key)).decode())
        return struct.unpack('<I', self._page.read_bytes()[:4])[0]

    def step_s(self) -> float:
        """Simulated seconds per hub step (its sim time over its steps, from diagnostics)."""
        steps = int(self.value('steps', '0'))
        if not steps or self.firmware_pid() is None:
            return 0.0                  # not yet in the hub's diagnostics
        return float(self.value('sim_time_s')) / steps


class _Station:
    """This process as the ground station: a probe node, its executor, the command streams."""

    def __init__(self, context, hub: _Hub) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from sensor_msgs.msg import JointState
        from aerial_manipulator.runtime.common import COMMAND_QOS
        self.node = Node('bench_station', context=context)
        self.hub = hub
        self.z = 0.0                                      # the latest height, m
        self.window: list[tuple[float, float]] | None = None   # (z m, pitch rad) when set
        self.node.create_subscription(DiagnosticArray, '/diagnostics', hub.on_diagnostics,
                                      COMMAND_QOS)
        self.node.create_subscription(Odometry, 'sim/ground_truth', self._on_truth,
                                      COMMAND_QOS)
        self.cmd = self.node.create_publisher(PoseStamped, 'cmd/pose', COMMAND_QOS)
        self.joints = self.node.create_publisher(JointState, 'arm/command', COMMAND_QOS)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.node)
        self._next_cmd = 0.0

    def _on_truth(self, msg) -> None:
        from aerial_manipulator.model.rotation import quat_to_euler_zyx
        q = msg.pose.pose.orientation
        pitch = float(quat_to_euler_zyx((q.x, q.y, q.z, q.w))[1])
        self.z = msg.pose.pose.position.z
        if self.window is not None:
            self.window.append((self.z, pitch))

    def spin(self, dt: float) -> None:
        """Spin once; send the hold point and the rest arm command when due."""
        self.ex.spin_once(timeout_sec=dt)
        now = time.monotonic()
        if now >= self._next_cmd and self.hub.step_s() > 0.0:
            self._next_cmd = now + 1.0 / COMMAND_RATE_HZ
            self.command()

    def command(self) -> None:
        from aerial_manipulator.runtime import convert
        stamp = convert.s_to_ns(self.hub.steps() * self.hub.step_s())
        self.joints.publish(convert.joint_state_msg(stamp, (0.0, 0.0)))
        self.cmd.publish(convert.pose_msg(stamp, HOLD, (0.0, 0.0, 0.0, 1.0)))

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def _bring_up(group, station: _Station, hub: _Hub, rtf: float, tmp: Path,
              l1_applied: bool) -> None:
    """Start the hub, the bridge and the graph; arm, take off, start the augmentation
    (``l1_applied`` False: l1_node's output remapped to :data:`L1_UNAPPLIED_TOPIC`)."""
    from aerial_manipulator.firmware_app.native import FIRMWARE_DIR
    from aerial_manipulator.harness.bridge_graph import arm, ground_params
    from aerial_manipulator.harness.procs import graph_ready, wait_until
    from aerial_manipulator.vehicle_config import config_dir
    graph_yaml = config_dir() / 'graph.yaml'
    spin, probe = station.spin, station.node
    group.start('virtual_crazyflie', params={
        'firmware': 'sitl', 'sitl_app': str(FIRMWARE_DIR), 'port': 0,
        'real_time_factor': float(rtf), 'sitl_log': str(tmp / 'firmware.log')})
    wait_until(lambda: hub.value('uri').startswith('udp://') and hub.firmware_pid(),
               spin=spin, timeout_s=120.0, what='virtual_crazyflie (SITL) up', group=group)
    ground = ground_params('full', True, {'filter_bandwidth_rad_s': L1_FILTER_RAD_S})
    at_hover = {n: ground.pop(n) for n in ('feedforward_node', 'l1_node')}
    for exe, params in ground.items():
        group.start(exe, params=params, params_file=graph_yaml)
    group.start('bridge_node', params={'uri': hub.value('uri'), 'use_sim_time': True,
                                       'toc_cache_dir': str(tmp / 'toc')})
    wait_until(lambda: graph_ready(probe, publishers={'odom': 1},
                                   subscribers={'odom': 1, 'imu': 1, 'cmd/pose': 1}),
               spin=spin, timeout_s=90.0, what='the ground graph', group=group)
    wait_until(lambda: int(hub.value('crtp.to_firmware', '0')) > 300, spin=spin,
               timeout_s=90.0, what='the bridge connected', group=group)
    arm(probe, spin, group, True)
    wait_until(lambda: station.z > HOLD[2] - 0.15, spin=spin,
               timeout_s=20.0 / rtf, what='the take-off to 1 m', group=group)
    l1_topic = 'control/l1' if l1_applied else L1_UNAPPLIED_TOPIC
    for exe, params in at_hover.items():
        group.start(exe, params=params, params_file=graph_yaml,
                    remaps=None if exe != 'l1_node' else {'control/l1': l1_topic})
    wait_until(lambda: graph_ready(probe, publishers={'control/feedforward': 1,
                                                      l1_topic: 1},
                                   subscribers={'imu': 3}),
               spin=spin, timeout_s=90.0, what='feedforward_node and l1_node', group=group)
    end = time.monotonic() + SETTLE_S / rtf
    while time.monotonic() < end:
        group.check_alive()
        spin(0.01)


def _measure(group, station: _Station, hub: _Hub, seconds: float) -> list[dict]:
    """Per 1 s wall window: RTF, CPU share per process (name → fraction of a core), and the
    truth samples (z m, pitch rad) received in it."""
    pids = {p.name: p.popen.pid for p in group.procs}
    pids['cf2 (firmware)'] = hub.firmware_pid()
    pids['this driver'] = os.getpid()
    step_s = hub.step_s()

    def sample():
        return time.monotonic(), hub.steps(), {**{n: cpu_s(f'/proc/{p}/stat')
                                                  for n, p in pids.items()},
                                               'host': host_busy_s()}
    rows, last = [], sample()
    end = last[0] + seconds
    while last[0] < end - 1e-3:
        while time.monotonic() < last[0] + 1.0:
            group.check_alive()
            station.spin(0.01)
        now = sample()
        dw = now[0] - last[0]
        truth, station.window = station.window, []
        rows.append({'rtf': (now[1] - last[1]) * step_s / dw, 'truth': truth,
                     'cpu': {n: (now[2][n] - last[2][n]) / dw for n in pids},
                     'host': (now[2]['host'] - last[2]['host']) / dw})
        last = now
    return rows


def _z_pitch(truth: list) -> str:
    """Median height m and largest |pitch| deg of truth samples."""
    if not truth:
        return '    no truth'
    return (f'{statistics.median(t[0] for t in truth):6.3f} '
            f'{math.degrees(max(abs(t[1]) for t in truth)):5.1f}')


def _report(rows: list[dict], resyncs: int, rtf: float, lag_max_ms: str = '?') -> list[str]:
    names = list(rows[0]['cpu'])
    short = {n: n.replace('_node', '').replace(' (firmware)', '')[:10] for n in names}
    out = ['window  RTF    ' + ' '.join(f'{short[n]:>10s}' for n in names) +
           '   z m |pitch|° (CPU % of one core; truth)']
    for i, r in enumerate(rows):
        out.append(f'{i + 1:6d}  {r["rtf"]:.3f}  ' +
                   ' '.join(f'{100 * r["cpu"][n]:10.0f}' for n in names) +
                   '  ' + _z_pitch(r['truth']))
    rtfs = [r['rtf'] for r in rows]
    out.append(f'RTF (target {rtf:g}) median {statistics.median(rtfs):.3f}  p5 {p5(rtfs):.3f}  '
               f'min {min(rtfs):.3f}  in {len(rows)} windows; hub resyncs {resyncs}')
    out.append(f'longest lag the hub caught up in the windows, ms: {lag_max_ms}')
    for n in names:
        cpu = [100 * r['cpu'][n] for r in rows]
        out.append(f'CPU {n:22s} median {statistics.median(cpu):5.1f} %  max {max(cpu):5.1f} %')
    total = sum(statistics.median(100 * r['cpu'][n] for r in rows) for n in names)
    host = statistics.median(100 * r['host'] for r in rows)
    out.append(f'CPU all of them        median sum {total:5.1f} % of one core; the host busy '
               f'{host:.0f} % of {100 * os.cpu_count()} % (other work {host - total:.0f} %)')
    truth = [t for r in rows for t in r['truth']]
    out.append(f'hover: height median m, max |pitch| deg: {_z_pitch(truth)} '
               f'({len(truth)} truth samples)')
    lost = next((i + 1 for i, r in enumerate(rows) if any(
        abs(math.degrees(p)) > LOST_PITCH_DEG or z < LOST_HEIGHT_M for z, p in r['truth'])),
                None)
    out.append('the vehicle hovered in every window' if lost is None else
               f'the vehicle was LOST in window {lost} (|pitch| > {LOST_PITCH_DEG:g} deg or '
               f'z < {LOST_HEIGHT_M:g} m): the windows after it are not a hover')
    return out


def run(seconds: float, rtf: float, log_dir: str | None = None,
        l1_applied: bool = True) -> int:
    """The graph phase (module docstring); 0, or 1 with the reason when it could not fly.
    ``log_dir``: keep every process' log and the firmware's console there (default: a
    temporary directory, removed)."""
    import rclpy
    from aerial_manipulator.crazyflie import sitl_build, sitl_protocol
    from aerial_manipulator.firmware_app.native import FIRMWARE_DIR
    from aerial_manipulator.harness.procs import ProcessError, ProcessGroup, reserved_domain
    from aerial_manipulator.vehicle_config import load_vehicle_config
    vcfg = load_vehicle_config()
    binary = sitl_build.sitl_binary(FIRMWARE_DIR, sysid=sitl_protocol.vehicle_sysid(vcfg),
                                    vcfg=vcfg)      # built (or cached) before the node needs it
    busy0, t0 = host_busy_s(), time.monotonic()
    time.sleep(2.0)
    print(f'load average before {os.getloadavg()}, {os.cpu_count()} CPUs, host busy '
          f'{100 * (host_busy_s() - busy0) / (time.monotonic() - t0):.0f} % (of '
          f'{100 * os.cpu_count()} %) over 2 s before the start; {binary}')
    hub = _Hub()
    with reserved_domain() as domain, tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(log_dir or tmp_s)
        tmp.mkdir(parents=True, exist_ok=True)
        context = rclpy.Context()
        rclpy.init(context=context)
        station = _Station(context, hub)
        group = ProcessGroup(tmp / 'logs')
        try:
            _bring_up(group, station, hub, rtf, tmp, l1_applied)
            resyncs0, station.window = int(hub.value('resyncs')), []
            lag0 = hub.value('lag_max_ms', '?')
            rows = _measure(group, station, hub, seconds)
            resyncs = int(hub.value('resyncs')) - resyncs0
        except ProcessError as exc:
            print(f'the graph run failed (domain {domain}): {exc}; the hub: {hub.values}')
            for p in group.procs:
                print(f'--- {p.name} (exit {p.popen.poll()}), log tail:\n{p.log_tail(8)}')
            return 1
        finally:
            group.stop()
            station.close()
            rclpy.try_shutdown(context=context)
    print(f'l1_node (filter {L1_FILTER_RAD_S:g} rad/s): output '
          f'{"applied" if l1_applied else "not applied, on " + L1_UNAPPLIED_TOPIC}')
    lag1 = hub.value('lag_max_ms', '?')
    lags = (f'{lag1} (before them {lag0})' if lag1 != lag0 else
            f'<= {lag0} (its value before them, the hub life\'s longest)')
    for line in _report(rows, resyncs, rtf, lags):
        print(line)
    print(f'load average after {os.getloadavg()}')
    return 0
