"""``preflight``: what can be checked of a vehicle before it flies, from the running graph.

    preflight [--namespace /cf1] [--seconds 3] [--min-mocap-hz 100] [--min-cell-v 3.7]
              [--max-rtt-ms 20]

Listens for ``--seconds`` to the vehicle's ``bridge_node`` (its ``/diagnostics``), its
``battery`` and ``mocap/pose``, then prints one line per check and exits 0 if every check
passed, 1 otherwise:

* link: the bridge is connected (else its first-contact problem, :mod:`~aerial_manipulator.
  crazyflie.link_status`, says why);
* firmware app: the bridge connects only to a firmware whose ``amapp.version`` equals
  :data:`~aerial_manipulator.crazyflie.appchannel_packet.VERSION`, so connected = checked;
* battery: volts per cell (``battery`` voltage / ``quadrotor.battery.cells``) ≥ ``--min-cell-v``;
* mocap: ``mocap/pose`` arrives at ≥ ``--min-mocap-hz``;
* link quality: the app channel's round trip (``app.rtt_ms_last50_max``) ≤ ``--max-rtt-ms``.

Servo travel is not seen from the graph: command each joint to its limits with the props off
(docs/hardware.md, "Before every flight").
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

from aerial_manipulator.crazyflie.appchannel_packet import VERSION


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str


def evaluate(diag: dict, battery_v: float | None, cells: int, mocap_hz: float,
             args) -> list[Check]:
    """The checks from what was heard (ROS-free: ``diag`` is the bridge's key/values)."""
    state = diag.get('value.link.state')
    problem = diag.get('value.link.problem', 'none')
    connected = state == 'connected'
    link = Check('link', connected, 'no bridge_node diagnostics heard' if not diag else
                 f'{diag.get("value.link.uri", "")} {state}'
                 + ('' if connected else f' ({problem}: {diag.get("value.link.last_error")})'))
    app = Check('firmware app', connected and not problem.startswith('app_'),
                f'amapp.version = {VERSION} (checked by the bridge at connect)' if connected
                else f'not checked: {problem}')
    if battery_v is None:
        batt = Check('battery', False, 'no battery message')
    else:
        per_cell = battery_v / cells
        batt = Check('battery', per_cell >= args.min_cell_v,
                     f'{battery_v:.2f} V = {per_cell:.2f} V/cell (>= {args.min_cell_v})')
    mocap = Check('mocap', mocap_hz >= args.min_mocap_hz,
                  f'mocap/pose at {mocap_hz:.0f} Hz (>= {args.min_mocap_hz:g})')
    rtt = diag.get('value.app.rtt_ms_last50_max')
    quality = Check('link quality', rtt is not None and float(rtt) <= args.max_rtt_ms,
                    'no app-channel round trip measured' if rtt is None else
                    f'app round trip {float(rtt):.1f} ms (<= {args.max_rtt_ms:g})')
    return [link, app, batt, mocap, quality]


def listen(namespace: str, seconds: float):
    """(bridge diagnostics, last battery voltage, mocap/pose rate Hz) heard in ``seconds``."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import BatteryState

    from aerial_manipulator.runtime.common import COMMAND_QOS, SUBSCRIBE_ANY_QOS
    node = rclpy.create_node('preflight', namespace=namespace or '/')
    heard = {'diag': {}, 'battery': None, 'poses': 0}
    bridge = f'{namespace.rstrip("/")}/bridge_node'

    def on_diag(msg) -> None:
        for st in msg.status:
            if st.name.endswith(bridge):
                heard['diag'] = {kv.key: kv.value for kv in st.values}
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, COMMAND_QOS)
    node.create_subscription(BatteryState, 'battery',
                             lambda m: heard.update(battery=float(m.voltage)), SUBSCRIBE_ANY_QOS)
    node.create_subscription(PoseStamped, 'mocap/pose',
                             lambda m: heard.update(poses=heard['poses'] + 1), SUBSCRIBE_ANY_QOS)
    try:
        end = time.monotonic() + 1.0                   # discovery before counting
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        heard['poses'], start = 0, time.monotonic()
        while time.monotonic() - start < seconds:
            rclpy.spin_once(node, timeout_sec=0.05)
        rate = heard['poses'] / (time.monotonic() - start)
    finally:
        node.destroy_node()
    return heard['diag'], heard['battery'], rate


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog='preflight', description=__doc__.split('\n\n')[0])
    ap.add_argument('--namespace', default='', help="the vehicle's namespace, e.g. /cf1")
    ap.add_argument('--seconds', type=float, default=3.0)
    ap.add_argument('--min-mocap-hz', type=float, default=100.0)
    ap.add_argument('--min-cell-v', type=float, default=3.7)
    ap.add_argument('--max-rtt-ms', type=float, default=20.0)
    ap.add_argument('--vehicle-config', default=None, help='vehicle YAML (battery cells)')
    args = ap.parse_args(argv)
    import rclpy

    from aerial_manipulator.dds import apply_dds_defaults
    from aerial_manipulator.vehicle_config import load_vehicle_config
    cells = load_vehicle_config(args.vehicle_config).quadrotor.battery.cells
    apply_dds_defaults()
    rclpy.init(args=['preflight'])
    try:
        diag, battery, rate = listen(args.namespace, args.seconds)
        checks = evaluate(diag, battery, cells, rate, args)
    finally:
        rclpy.try_shutdown()
    for c in checks:
        print(f'{"ok  " if c.ok else "FAIL"} {c.name}: {c.detail}', flush=True)
    return 0 if all(c.ok for c in checks) else 1


if __name__ == '__main__':
    sys.exit(main())
