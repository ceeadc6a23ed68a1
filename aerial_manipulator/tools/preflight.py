"""``preflight``: what can be checked of a vehicle before it flies, from the running graph.

    preflight [--namespace /cf1] [--seconds 3] [--min-mocap-hz 100] [--min-cell-v 3.7]
              [--max-rtt-ms 20] [--servo-travel 0.2] [--servo-timeout 2]

Listens for ``--seconds`` to the vehicle's ``bridge_node`` (its ``/diagnostics``), its
``battery`` and ``mocap/pose``, then prints one line per check and exits 0 if every check
passed, 1 otherwise:

* link: the bridge is connected (else its first-contact problem, :mod:`~aerial_manipulator.
  crazyflie.link_status`, says why);
* firmware app: the bridge connects only to a firmware whose ``amapp.version`` equals
  :data:`~aerial_manipulator.crazyflie.appchannel_packet.VERSION`, so connected = checked;
* battery: volts per cell (``battery`` voltage / ``quadrotor.battery.cells``) ≥ ``--min-cell-v``;
* mocap: ``mocap/pose`` arrives at ≥ ``--min-mocap-hz``;
* link quality: the app channel's round trip (``app.rtt_ms_last50_max``) ≤ ``--max-rtt-ms``;
* servo travel (props off: the arm moves): each joint in turn is commanded on ``arm/command``
  to ``+--servo-travel`` rad (within its joint limits) and back to 0, the other held at 0, and
  must be seen on ``arm/command_applied`` — the angle the app drives, from its pulse log —
  at the app's own pulse for that angle (:func:`~aerial_manipulator.crazyflie.vehicle_app.
  servo_pulse_us` with the vehicle config's ``servo_pwm``: the same µs) within
  ``--servo-timeout`` s. A servo that stays put or stops short is named with the pulse it
  got and the pulse it should have; ``--servo-travel 0`` skips the check. The servos have no
  position feedback: the arm itself moving is for the eye.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

from aerial_manipulator.crazyflie.appchannel_packet import VERSION
from aerial_manipulator.crazyflie.vehicle_app import servo_angle_rad, servo_pulse_us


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


@dataclass(frozen=True)
class ServoStep:
    """One commanded servo position: joint index, command (rad), the angles the app drove
    before and at the end (rad, None if never heard), time to reach it (s, None if not)."""
    joint: int
    command: tuple[float, float]
    before: tuple[float, float] | None
    applied: tuple[float, float] | None
    reached_s: float | None


def servo_targets(vehicle, travel_rad: float) -> list[tuple[int, tuple[float, float]]]:
    """(joint, command) in order: joint1 to +travel and back to 0, then joint2; the travel
    held inside each joint's limits."""
    limits = (vehicle.manipulator.joint1_limits_rad, vehicle.manipulator.joint2_limits_rad)
    out = []
    for j, (_, hi) in enumerate(limits):
        d = min(travel_rad, hi)
        out += [(j, (d, 0.0) if j == 0 else (0.0, d)), (j, (0.0, 0.0))]
    return out


def servo_checks(steps: list[ServoStep], vehicle, timeout_s: float) -> list[Check]:
    """One check per joint from its steps (ROS-free)."""
    checks = []
    for j in sorted({s.joint for s in steps}):
        mine = [s for s in steps if s.joint == j]
        name = f'servo joint{j + 1}'
        bad = next((s for s in mine if s.reached_s is None), None)
        if bad is None:
            d = mine[0].command[j]
            times = ' / '.join(f'{s.reached_s:.2f}' for s in mine)
            checks.append(Check(name, True, f'{d:+.2f} rad and back followed in {times} s '
                                f'(app drives {servo_pulse_us(vehicle, j, d)} µs at {d:+.2f})'))
            continue
        checks.append(Check(name, False, _servo_failure(bad, vehicle, timeout_s)))
    return checks


def _servo_failure(step: ServoStep, vehicle, timeout_s: float) -> str:
    """What a servo step that was not reached did, and what to look at."""
    j, letter = step.joint, f's{step.joint + 1}'
    head = (f'commanded {step.command[j]:+.2f} rad '
            f'({servo_pulse_us(vehicle, j, step.command[j])} µs), ')
    if step.applied is None:
        return head + ('no arm/command_applied heard from the bridge (a firmware that does '
                       f'not log amapp.{letter}Us?)')
    a = step.applied[j]
    drives = (f'the app drives {a:+.3f} rad ({round(applied_pulse_us(vehicle, j, a))} µs) '
              f'after {timeout_s:g} s')
    if step.before is not None and step.before[j] == a:
        return head + (f'did not move: {drives} — the command does not reach the app, or '
                       'the app clamps it to nothing (amapp.servoMaxRad = 0?)')
    return head + (f'stopped short: {drives} — the app clamps it (amapp.servoMaxRad, '
                   f'amapp.{letter}MinRad/{letter}MaxRad) or its amapp.{letter}CentreUs/'
                   f'{letter}GainUsRad differ from servo_pwm in the vehicle config')


def applied_pulse_us(vehicle, index: int, angle_rad: float) -> float:
    """The pulse, µs, that ``angle_rad`` on ``arm/command_applied`` came from."""
    pwm = vehicle.servo_pwm
    return pwm.centre_us[index] + pwm.gain_us_per_rad[index] * angle_rad


def sweep_servos(node, heard: dict, vehicle, travel_rad: float,
                 timeout_s: float) -> list[ServoStep]:
    """Command :func:`servo_targets` on ``arm/command`` (every 50 ms, as a programme would)
    and wait, each, for ``arm/command_applied`` to show the app's pulse for it (±0.5 µs)."""
    import rclpy
    from sensor_msgs.msg import JointState

    from aerial_manipulator.runtime.common import COMMAND_QOS
    from aerial_manipulator.runtime.convert import joint_state_msg
    pub = node.create_publisher(JointState, 'arm/command', COMMAND_QOS)
    steps = []
    for j, cmd in servo_targets(vehicle, travel_rad):
        want = [servo_angle_rad(vehicle, i, servo_pulse_us(vehicle, i, c))
                for i, c in enumerate(cmd)]
        tol = [0.5 / abs(g) for g in vehicle.servo_pwm.gain_us_per_rad]
        t0, reached, before = time.monotonic(), None, heard['applied']
        while reached is None and time.monotonic() - t0 < timeout_s:
            pub.publish(joint_state_msg(time.time_ns(), cmd))
            end = time.monotonic() + 0.05
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.01)
            got = heard['applied']
            if got is not None and all(abs(g - w) <= t for g, w, t in zip(got, want, tol)):
                reached = time.monotonic() - t0
        steps.append(ServoStep(j, cmd, before, heard['applied'], reached))
    return steps


def listen(namespace: str, seconds: float, vehicle=None, travel_rad: float = 0.0,
           timeout_s: float = 2.0):
    """(bridge diagnostics, last battery voltage, mocap/pose rate Hz) heard in ``seconds``,
    then the servo sweep's steps (none without ``travel_rad`` or a connected link)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import BatteryState, JointState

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
    node.create_subscription(JointState, 'arm/command_applied',
                             lambda m: heard.update(applied=tuple(m.position)), COMMAND_QOS)
    heard['applied'] = None
    try:
        end = time.monotonic() + 1.0                   # discovery before counting
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        heard['poses'], start = 0, time.monotonic()
        while time.monotonic() - start < seconds:
            rclpy.spin_once(node, timeout_sec=0.05)
        rate = heard['poses'] / (time.monotonic() - start)
        steps = []
        if travel_rad > 0 and heard['diag'].get('value.link.state') == 'connected':
            steps = sweep_servos(node, heard, vehicle, travel_rad, timeout_s)
    finally:
        node.destroy_node()
    return heard['diag'], heard['battery'], rate, steps


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog='preflight', description=__doc__.split('\n\n')[0])
    ap.add_argument('--namespace', default='', help="the vehicle's namespace, e.g. /cf1")
    ap.add_argument('--seconds', type=float, default=3.0)
    ap.add_argument('--min-mocap-hz', type=float, default=100.0)
    ap.add_argument('--min-cell-v', type=float, default=3.7)
    ap.add_argument('--max-rtt-ms', type=float, default=20.0)
    ap.add_argument('--servo-travel', type=float, default=0.2,
                    help='rad each servo is moved and back (props off); 0 = not checked')
    ap.add_argument('--servo-timeout', type=float, default=2.0,
                    help='s for arm/command_applied to show each servo command')
    ap.add_argument('--vehicle-config', default=None,
                    help='vehicle YAML (battery cells, servo pulses, joint limits)')
    args = ap.parse_args(argv)
    import rclpy

    from aerial_manipulator.dds import apply_dds_defaults
    from aerial_manipulator.vehicle_config import load_vehicle_config
    vehicle = load_vehicle_config(args.vehicle_config)
    if args.servo_travel < 0:
        ap.error(f'--servo-travel must be >= 0 rad, got {args.servo_travel}')
    apply_dds_defaults()
    rclpy.init(args=['preflight'])
    try:
        diag, battery, rate, steps = listen(args.namespace, args.seconds, vehicle,
                                            args.servo_travel, args.servo_timeout)
        checks = evaluate(diag, battery, vehicle.quadrotor.battery.cells, rate, args)
        checks += servo_checks(steps, vehicle, args.servo_timeout)
    finally:
        rclpy.try_shutdown()
    for c in checks:
        print(f'{"ok  " if c.ok else "FAIL"} {c.name}: {c.detail}', flush=True)
    return 0 if all(c.ok for c in checks) else 1


if __name__ == '__main__':
    sys.exit(main())
