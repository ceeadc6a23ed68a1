"""``live_view``: the flight in the browser, served from this machine by viser.

    live_view [--namespace /cf1] [--port 8080] [--host 127.0.0.1]   # the running graph
    live_view --bag DIR [--namespace /cf1]                          # a recorded flight

Open ``http://127.0.0.1:8080`` (no account, no hosted app: viser's web client ships in its
wheel). The page shows the vehicle, both links and the payload in 3D (the package's URDF,
:mod:`aerial_manipulator.lab.urdf`, posed by ``mocap/pose`` and ``arm/joint_states``), the
setpoint (``cmd/pose``, orange), and the last ``--window`` seconds of the signals of
:mod:`aerial_manipulator.lab.flight_series`: pitch and its reference, position error, u_ff,
u_a and σ̂, the joint angles. From a bag it plays on its own wall clock with a play/pause
button, looping at the end. Any number of browsers may watch; each gets the same scene.

Units on the page: degrees for angles, cm for the position error, N·m for torques. The scene
is lit by plain lights, without an environment map, so it draws at once in software WebGL (a
laptop without a GPU).
"""
from __future__ import annotations

import argparse
import contextlib
import math
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from aerial_manipulator.lab.flight_series import TOPICS, FlightSeries
from aerial_manipulator.lab.urdf import build_urdf
from aerial_manipulator.vehicle_config import load_vehicle_config

UPDATE_HZ = 10.0        # the 3D scene
PLOT_EVERY = 5          # the plots at UPDATE_HZ / 5: software WebGL (headless) keeps up
DEG = 180.0 / math.pi
CHARTS = (  # title, signals, scale to display units, colours
    ('pitch θ and reference, deg', ('pitch', 'pitch_ref'), DEG, ('#1f77b4', '#ff7f0e')),
    ('position error, cm', ('pos_error',), 100.0, ('#d62728',)),
    ('u_ff, u_a, σ̂ (pitch), N·m', ('u_ff', 'u_a', 'sigma_hat'), 1.0,
     ('#2ca02c', '#9467bd', '#8c564b')),
    ('joint angles α, β (body), deg', ('joint1', 'joint2'), DEG, ('#17becf', '#bcbd22')),
)


class Page:
    """The viser scene and GUI of one flight, updated from a :class:`FlightSeries`."""

    def __init__(self, server, urdf_path: Path, series: FlightSeries) -> None:
        import viser
        from viser.extras import ViserUrdf
        self.server, self.series = server, series
        server.scene.set_up_direction('+z')
        # Lit by viser's default lights only: an environment map is prefiltered on the GPU
        # when a page opens, which in software WebGL (a laptop without a GPU, headless
        # Chromium) stalled the page's drawing for 10-30 s.
        server.scene.configure_environment_map(hdri=None)
        server.scene.add_light_ambient('/ambient', intensity=1.5)
        server.initial_camera.position = (0.9, -0.9, 1.45)   # beside the 1 m hover point
        server.initial_camera.look_at = (0.0, 0.0, 0.9)
        server.scene.add_grid('/ground', width=4.0, height=4.0, cell_size=0.5)
        self.vehicle = server.scene.add_frame('/vehicle', show_axes=True, axes_length=0.1,
                                              axes_radius=0.004, position=(0.0, 0.0, 0.05))
        self.urdf = ViserUrdf(server, urdf_path, root_node_name='/vehicle')
        self.setpoint = server.scene.add_icosphere('/setpoint', radius=0.03,
                                                   color=(255, 140, 0), visible=False)
        self.status = server.gui.add_markdown('waiting for the first message …')
        self.plots = []
        for title, names, _, colours in CHARTS:
            data = series.chart(names, n=2)
            spec = (viser.uplot.Series(label='t, s'),) + tuple(
                viser.uplot.Series(label=n, stroke=c, width=2) for n, c in zip(names, colours))
            scales = {'x': viser.uplot.Scale(time=False, auto=False,
                                             range=(-series.window_s, 0.0)),
                      'y': viser.uplot.Scale(auto=True)}
            self.plots.append(server.gui.add_uplot(data=data, series=spec, title=title,
                                                   scales=scales, aspect=2.0))

    def update(self, note: str = '', *, plots: bool = True) -> None:
        snap = self.series.snapshot
        if snap.position is not None:
            x, y, z, w = snap.quaternion
            self.vehicle.position = tuple(snap.position)
            self.vehicle.wxyz = (w, x, y, z)
        self.urdf.update_cfg(snap.joints)
        if snap.setpoint is not None:
            self.setpoint.position = tuple(snap.setpoint)
            self.setpoint.visible = True
        for plot, (_, names, scale, _) in zip(self.plots if plots else (), CHARTS):
            t, *values = self.series.chart(names, n=100)
            plot.data = (t, *(v * scale for v in values))
        where = ('—' if snap.position is None else
                 ', '.join(f'{v:+.2f}' for v in snap.position))
        missing = self.series.missing()
        self.status.content = (f'**t = {snap.t_s:.2f} s** · position {where} m · '
                               f'{snap.messages} messages · '
                               f'{len(self.server.get_clients())} viewer(s) {note}'
                               + (f' · no data (shown as 0): {", ".join(missing)}'
                                  if missing else ''))


class BagSource:
    """A bag's messages fed to the series on a wall clock of its own (play/pause, loop)."""

    def __init__(self, path: Path, namespace: str, series: FlightSeries) -> None:
        from aerial_manipulator.bag.reader import read_topics
        by_topic = read_topics(path, list(TOPICS), namespace=namespace)
        self.messages = sorted(((t, topic, m) for topic, ms in by_topic.items()
                                for t, m in ms), key=lambda x: x[0])
        if not self.messages:
            raise SystemExit(f'live_view: bag {path} has none of {list(TOPICS)} under '
                             f'namespace {namespace or "/"!r}')
        self.series = series
        self.t0 = self.messages[0][0]
        self.duration_ns = self.messages[-1][0] - self.t0
        self.playing = True
        self._pos_ns = 0
        self._index = 0

    def advance(self, dt_s: float) -> None:
        if not self.playing:
            return
        self._pos_ns += int(dt_s * 1e9)
        if self._pos_ns > self.duration_ns:          # loop
            self._pos_ns, self._index = 0, 0
            self.series.clear()
        end = self.t0 + self._pos_ns
        while self._index < len(self.messages) and self.messages[self._index][0] <= end:
            _, topic, msg = self.messages[self._index]
            self.series.add_message(topic, msg)
            self._index += 1

    def note(self) -> str:
        state = 'playing' if self.playing else 'paused'
        return f'· bag {state} {self._pos_ns * 1e-9:.1f} / {self.duration_ns * 1e-9:.1f} s'


def _live_node(namespace: str, series: FlightSeries):
    """An rclpy node feeding ``series`` from the graph (best-effort: any publisher matches)."""
    import rclpy
    from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
    from sensor_msgs.msg import Imu, JointState

    from aerial_manipulator.runtime.common import SUBSCRIBE_ANY_QOS
    types = {'mocap/pose': PoseStamped, 'cmd/pose': PoseStamped, 'imu': Imu,
             'control/attitude_reference': Vector3Stamped, 'control/feedforward': WrenchStamped,
             'control/l1': WrenchStamped, 'l1/disturbance': WrenchStamped,
             'arm/joint_states': JointState}
    node = rclpy.create_node('live_view', namespace=namespace or '/')
    for topic in TOPICS:
        node.create_subscription(types[topic], topic,
                                 lambda m, t=topic: series.add_message(t, m), SUBSCRIBE_ANY_QOS)
    return node


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='live_view', description=__doc__.split('\n\n')[0])
    ap.add_argument('--bag', type=Path, help='play this rosbag2 directory instead of the graph')
    ap.add_argument('--namespace', default='', help="the vehicle's namespace, e.g. /cf1")
    ap.add_argument('--port', type=int, default=8080, help='HTTP port (default 8080)')
    ap.add_argument('--host', default='127.0.0.1', help='address to serve on (default '
                    '127.0.0.1: this machine only)')
    ap.add_argument('--window', type=float, default=10.0, help='seconds of the time series')
    ap.add_argument('--vehicle-config', default=None, help='vehicle YAML for the URDF')
    return ap


def serve(args, stop: threading.Event) -> int:
    import viser
    series = FlightSeries(window_s=args.window)
    urdf_path = Path(args.out_dir) / 'aerial_manipulator.urdf'
    urdf_path.write_text(build_urdf(load_vehicle_config(args.vehicle_config)))
    bag = BagSource(args.bag, args.namespace, series) if args.bag else None
    server = viser.ViserServer(host=args.host, port=args.port, verbose=False)
    if server.get_port() != args.port:
        server.stop()
        print(f'live_view: port {args.port} is in use; choose another with --port N',
              file=sys.stderr, flush=True)
        return 1
    page = Page(server, urdf_path, series)

    @server.on_client_connect
    def _(client) -> None:
        print(f'live_view: viewer {client.client_id} joined '
              f'({len(server.get_clients())} watching)', flush=True)

    @server.on_client_disconnect
    def _(client) -> None:
        print(f'live_view: viewer {client.client_id} left '
              f'({len(server.get_clients())} watching)', flush=True)
    if bag is not None:
        button = server.gui.add_button('pause')

        @button.on_click
        def _(_event) -> None:
            bag.playing = not bag.playing
            button.label = 'pause' if bag.playing else 'play'
    print(f'live_view: http://{args.host}:{server.get_port()}/', flush=True)
    node = None if bag else _live_node(args.namespace, series)
    last, tick = time.monotonic(), 0
    try:
        while not stop.is_set():
            tick += 1
            now = time.monotonic()
            if bag is not None:
                bag.advance(now - last)
            last = now
            page.update(bag.note() if bag else '', plots=tick % PLOT_EVERY == 0)
            if node is not None:
                import rclpy
                rclpy.spin_once(node, timeout_sec=0.0)
                end = time.monotonic() + 1.0 / UPDATE_HZ
                while time.monotonic() < end and not stop.is_set():
                    rclpy.spin_once(node, timeout_sec=0.01)
            else:
                stop.wait(1.0 / UPDATE_HZ)
    finally:
        server.stop()
        if node is not None:
            node.destroy_node()
    return 0


def main(argv: list[str] | None = None) -> int:
    import tempfile
    argv = sys.argv[1:] if argv is None else argv
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    args = _parser().parse_args(argv[:len(argv) - len(ros_args)])
    if args.bag is not None and not (args.bag / 'metadata.yaml').is_file():
        print(f'live_view: --bag {args.bag}: not a rosbag2 directory (no metadata.yaml)',
              file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    import rclpy

    from aerial_manipulator.dds import apply_dds_defaults
    apply_dds_defaults()
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=['live_view', *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    try:
        with tempfile.TemporaryDirectory(prefix='live_view_') as tmp:
            args.out_dir = tmp
            return serve(args, stop)
    finally:
        rclpy.try_shutdown()


@contextlib.contextmanager
def in_background(namespace: str, port: int, log_path: Path, *, timeout_s: float = 60.0):
    """``live_view --namespace NS --port PORT`` as a child (its output in ``log_path``) for the
    ``with`` block; yields its URL. For ``flight --live``: the child inherits the job's
    ``ROS_DOMAIN_ID``."""
    from aerial_manipulator.harness.procs import find_executable
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, 'w') as log:
        proc = subprocess.Popen([find_executable('live_view'), '--namespace', namespace,
                                 '--port', str(port)], stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
    try:
        end = time.monotonic() + timeout_s
        while not (m := re.search(r'live_view: (http://\S+)', log_path.read_text())):
            if proc.poll() is not None or time.monotonic() > end:
                raise RuntimeError(f'live_view did not start: {log_path.read_text()[-500:]}')
            time.sleep(0.1)
        yield m[1]
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


if __name__ == '__main__':
    sys.exit(main())
