"""Headless scenarios of the thesis' chapter 5, their trajectories and the metrics table.

A :class:`Scenario` says what flies (controller, augmentation, payloads), what the arm does
(:func:`swing_profile` etc.) and for how long; :func:`run_scenario` flies it in the
:class:`~aerial_manipulator.sim.simulator.Simulator` with the
:class:`~aerial_manipulator.sim.graph.InProcessGraph` and records a :class:`Trajectory` at
100 Hz. :func:`metrics` and :func:`markdown_table` make the table ``reproduce`` writes (and the
ROS main job can reuse on its own recordings: it needs only the arrays named in
:class:`Trajectory`).

Conventions: errors are ground truth minus reference; pitch in degrees in the table
(θ > 0 nose down); position error is the Euclidean distance to the position setpoint, m;
"peak torque" is the largest |commanded pitch moment| (baseline + augmentation), N·m.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.sim.compiled import make_simulator
from aerial_manipulator.sim.graph import InProcessGraph

ArmProfile = Callable[[float], tuple[float, float]]
#: The in-process graph is called every 2 ms of sim time (its 500 Hz tick); arm command,
#: setpoint and the recorded row every 10 ms (100 Hz), whatever ``physics.timestep_s``.
GRAPH_PERIOD_S, SAMPLE_PERIOD_S = 0.002, 0.01


def smooth_move(t: float, t0: float, duration: float, start: float, end: float) -> float:
    """Cosine blend from ``start`` to ``end`` (rad) over [t0, t0 + duration] s."""
    if t <= t0:
        return start
    if t >= t0 + duration:
        return end
    return start + (end - start) * 0.5 * (1.0 - math.cos(math.pi * (t - t0) / duration))


def waypoint_profile(start: float, moves: tuple[tuple[float, float, float], ...]) -> ArmProfile:
    """Both links from ``start`` (rad, body-relative) through ``moves`` of (t0 s, target rad,
    duration s), each a cosine blend (see :func:`smooth_move`)."""
    def profile(t: float) -> tuple[float, float]:
        a = start
        for t0, target, duration in moves:
            a = smooth_move(t, t0, duration, a, target)
        return a, a
    return profile


def swing_profile(t_swing: float, *, duration: float = 1.0, settle_s: float = 2.0,
                  start: float = -math.pi / 2, end: float = math.pi / 2) -> ArmProfile:
    """The 5.1.2 manoeuvre: from hanging (0) the links reach ``start`` slowly (over
    ``settle_s`` s, ending ``settle_s`` s before the swing, so every controller starts the
    swing settled), then swing both from ``start`` to ``end`` in ``duration`` s at
    ``t_swing``. Default fully forward (−π/2, reaching horizontally) to fully backward."""
    t_reach = max(0.0, t_swing - 2.0 * settle_s)
    return waypoint_profile(0.0, ((t_reach, start, settle_s), (t_swing, end, duration)))


@dataclass(frozen=True)
class Scenario:
    """One headless run. Angles rad, masses kg, times s; ``hold`` is the position setpoint (m).

    ``setpoint='attitude'`` holds a zero attitude reference with altitude hold at ``hold[2]``
    (the thesis' simulations, 5.1); ``'position'`` holds ``hold`` (its flight tests, 5.2).
    ``payload_kg`` is physical, added at ``payload_time_s``; ``modelled_payload_kg`` is what
    the feedforward (and geometric mass) believe. ``gravity_reference`` is the feedforward's
    gravity form ('world' the thesis', 'specific_force'); ``l1_inertia`` the L1's J_0 basis.
    ``start_landed``: start on the ground, disarmed, and arm at t = 0 (else hovering at
    ``hold``); ``hold_profile(t) -> (x, y, z)`` m moves the setpoint (default ``hold``);
    ``disarm_on_touchdown``: disarm once :class:`~aerial_manipulator.sim.programme.Touchdown`
    sees the vehicle on its gear (:mod:`aerial_manipulator.sim.programme`).
    """

    name: str
    duration_s: float
    arm: ArmProfile
    controller: str = 'pi'
    feedforward: str = 'off'
    l1: bool = False
    setpoint: str = 'attitude'
    hold: tuple = (0.0, 0.0, 1.0)
    payload_kg: float = 0.0
    payload_time_s: float = 0.0
    modelled_payload_kg: float = 0.0
    tap: str = 'vehicle'
    inertial_gravity: bool = True
    gravity_reference: str = 'world'
    l1_inertia: str = 'vehicle'
    metric_window_s: tuple = (0.0, math.inf)
    sim_overrides: dict = field(default_factory=dict)
    seed: int = 0
    start_landed: bool = False
    hold_profile: Callable | None = None
    disarm_on_touchdown: bool = False

    def setpoint_at(self, t: float) -> tuple:
        """The position setpoint at ``t`` s, m (world)."""
        return self.hold if self.hold_profile is None else tuple(self.hold_profile(t))


@dataclass
class Trajectory:
    """Samples at 100 Hz: t (s), position/position_ref (m, world), rpy/rpy_ref (rad, truth and
    onboard reference), arm_command/arm_angles (rad, body-relative), u_ff, u_l1 and
    pitch_moment (N·m), thrust (N), motors_on (bool; None where not recorded). Arrays, one
    row per sample."""

    name: str
    t: np.ndarray
    position: np.ndarray
    position_ref: np.ndarray
    rpy: np.ndarray
    rpy_ref: np.ndarray
    arm_command: np.ndarray
    arm_angles: np.ndarray
    u_ff: np.ndarray
    u_l1: np.ndarray
    pitch_moment: np.ndarray
    thrust: np.ndarray
    window: tuple = (0.0, math.inf)
    diverged: bool = False
    motors_on: np.ndarray | None = None


def _configs(vcfg, scfg, sc: Scenario):
    from aerial_manipulator.sim.config import sim_config_from_mapping
    from aerial_manipulator.vehicle_config import merge as _merge
    v = dataclasses.replace(vcfg, manipulator=dataclasses.replace(
        vcfg.manipulator, modelled_payload_kg=sc.modelled_payload_kg))
    over = _merge(_merge({}, {'firmware': {'controller': sc.controller}}), sc.sim_overrides)
    s = sim_config_from_mapping(_merge(_as_mapping(scfg), over))
    return v, s


def _as_mapping(cfg) -> dict:
    d = dataclasses.asdict(cfg)
    d.pop('source', None)
    return d


def _send_setpoint(sim, sc: Scenario, t: float) -> None:
    if sc.setpoint == 'position':
        sim.set_position_setpoint(sc.setpoint_at(t), 0.0, t)
    else:
        sim.set_attitude_setpoint((0.0, 0.0, 0.0), sc.setpoint_at(t)[2], t)


def start(sim, sc: Scenario) -> None:
    """Put ``sim`` in the scenario's start state: hovering at ``hold``, or landed at its
    (x, y) and armed (the ground station's arm call at t = 0)."""
    sim.reset(airborne=not sc.start_landed, position=sc.hold, arm_angles=sc.arm(0.0))
    if sc.start_landed:
        sim.arm(True)


def touchdown_detector(sim, sc: Scenario):
    """The scenario's :class:`~aerial_manipulator.sim.programme.Touchdown`, or None."""
    if not sc.disarm_on_touchdown:
        return None
    from aerial_manipulator.sim.programme import Touchdown
    return Touchdown(sim.scfg.physics.landing_gear_height_m)


def run_scenario(vcfg, scfg, sc: Scenario, *, firmware_impl: str = 'python',
                 graph_factory=InProcessGraph) -> Trajectory:
    """Fly ``sc`` from a hover at ``sc.hold`` and return its :class:`Trajectory`.
    ``firmware_impl`` 'c' flies the vehicle app's compiled law (:mod:`.firmware_c`),
    'compiled' the same with the whole vehicle loop compiled (:mod:`.compiled`);
    ``graph_factory(vcfg, **options)`` builds the ground side (default the
    :class:`InProcessGraph`; :mod:`.l1_geometric_flight` passes the geometric L1's)."""
    v, s = _configs(vcfg, scfg, sc)
    sim = make_simulator(v, s, seed=sc.seed, firmware_impl=firmware_impl)
    arm0 = sc.arm(0.0)
    start(sim, sc)
    touchdown = touchdown_detector(sim, sc)
    graph = graph_factory(v, feedforward=sc.feedforward, l1=sc.l1, tap=sc.tap,
                          inertial_gravity=sc.inertial_gravity,
                          gravity_reference=sc.gravity_reference, l1_inertia=sc.l1_inertia)
    graph.reset(arm0)
    rows = []
    steps = round(sc.duration_s / sim.dt)
    payload_on = sc.payload_kg <= 0.0
    sub = max(1, round(GRAPH_PERIOD_S / sim.dt))      # physics steps per graph call
    every = max(1, round(SAMPLE_PERIOD_S / sim.dt))   # physics steps per recorded row
    for k in range(0, steps, sub):
        t = sim.time_s
        if not payload_on and t >= sc.payload_time_s - 1e-9:
            sim.set_payload(sc.payload_kg)
            payload_on = True
        cmd = sc.arm(t)
        if k % every == 0:
            sim.set_arm_command(cmd, t)
            _send_setpoint(sim, sc, t)
            rows.append(_row(sim, sc, cmd, graph))
            if touchdown is not None and not touchdown.done:
                if touchdown.update(t, sim.ground_truth().position[2]):
                    sim.arm(False)
        out = sim.step(sub)
        graph.process(sim, out, cmd)
    traj = _trajectory(sc, rows)
    traj.diverged = sim.plant.diverged
    return traj


def _row(sim, sc: Scenario, cmd, graph) -> list:
    g = sim.ground_truth()
    fw = sim.firmware
    rpy = quat_to_euler_zyx(g.quaternion)
    ref = fw.attitude_ref
    return [g.stamp, *g.position, *sc.setpoint_at(g.stamp), *rpy, *ref, *cmd, *g.arm_angles,
            graph.u_ff, graph.u_l1[1], fw.moment[1], fw.thrust_n, float(fw.motors_on())]


def _trajectory(sc: Scenario, rows) -> Trajectory:
    a = np.array(rows, dtype=float)
    return Trajectory(sc.name, a[:, 0], a[:, 1:4], a[:, 4:7], a[:, 7:10], a[:, 10:13],
                      a[:, 13:15], a[:, 15:17], a[:, 17], a[:, 18], a[:, 19], a[:, 20],
                      sc.metric_window_s, motors_on=a[:, 21] > 0.5)


def metrics(traj: Trajectory, window: tuple | None = None) -> dict:
    """Peak and RMS pitch error (deg), peak and RMS position error (m), peak |pitch moment|
    (N·m) and the final-second mean |pitch error| (deg, "steady") inside ``window`` (s);
    ``lost`` is True when control was lost anywhere in the run (|roll| or |pitch| > 60°, or
    the airframe below 0.2 m, or MuJoCo diverged): the errors then describe a crash."""
    lo, hi = traj.window if window is None else window
    m = (traj.t >= lo) & (traj.t <= hi)
    e_th = np.degrees(traj.rpy[m, 1] - traj.rpy_ref[m, 1])
    e_p = np.linalg.norm(traj.position[m] - traj.position_ref[m], axis=1)
    t = traj.t[m]
    tail = t >= t[-1] - 1.0
    return {
        'peak_pitch_error_deg': float(np.max(np.abs(e_th))),
        'rms_pitch_error_deg': float(np.sqrt(np.mean(e_th ** 2))),
        'steady_pitch_error_deg': float(abs(np.mean(e_th[tail]))),
        'peak_position_error_m': float(np.max(e_p)),
        'rms_position_error_m': float(np.sqrt(np.mean(e_p ** 2))),
        'peak_torque_nm': float(np.max(np.abs(traj.pitch_moment[m]))),
        'lost': bool(traj.diverged or np.any(np.abs(traj.rpy[:, :2]) > math.radians(60.0))
                     or np.any(traj.position[:, 2] < 0.2)),
    }


_COLUMNS = (('peak_pitch_error_deg', 'peak pitch err (deg)', '{:.3f}'),
            ('rms_pitch_error_deg', 'RMS pitch err (deg)', '{:.3f}'),
            ('peak_position_error_m', 'peak pos err (m)', '{:.4f}'),
            ('rms_position_error_m', 'RMS pos err (m)', '{:.4f}'),
            ('peak_torque_nm', 'peak torque (N·m)', '{:.4f}'))


def markdown_table(rows: list[tuple[str, dict]]) -> str:
    """A Markdown table of (scenario name, :func:`metrics` dict) rows."""
    head = '| scenario | ' + ' | '.join(c[1] for c in _COLUMNS) + ' |'
    sep = '|---|' + '---:|' * len(_COLUMNS)
    body = ['| ' + name + (' (lost control)' if m.get('lost') else '') + ' | '
            + ' | '.join(fmt.format(m[k]) for k, _, fmt in _COLUMNS) + ' |' for name, m in rows]
    return '\n'.join([head, sep, *body]) + '\n'


# ------------------------------------------------------------------ chapter 5 scenario sets
_THESIS_SIM = {'radio': {'latency_s': 0.0}}   # 5.1 ran in Simulink: no radio in the loop
PAYLOAD_KG = 0.025                            # [thesis] 25 g at the end effector
#: The feedforward's gravity form in the chapter-5 runs (control.feedforward module doc).
#: Measured with the committed tune, 'specific_force' vs the thesis' 'world': swing with ff
#: peak 1.33° vs 1.43°; 25 g pick-up with ff alone RMS 6.25° vs 7.71°, with ff + L1 1.92° vs
#: 1.96°; payload through the swing with ff RMS 15.8° vs 19.0°; geometric flight, full
#: compensation, peak position error 4.3 vs 4.7 cm (no payload), 0.20 vs 0.28 m (25 g
#: modelled). Lower on all but the static-compensation peaks (3.9° vs 3.7°, no payload):
#: the world form adds a spurious +G θ pitch stiffness on a free-flying vehicle.
GRAVITY_REFERENCE = 'specific_force'


def fig52_scenarios() -> list[Scenario]:
    """5.1.2: zero pitch reference, 1 s swing fully forward → fully backward, no payload."""
    return [Scenario(f'5.2 swing, {label}', 8.0, swing_profile(5.0), feedforward=ff,
                     metric_window_s=(5.0, 8.0), sim_overrides=_THESIS_SIM,
                     gravity_reference=GRAVITY_REFERENCE)
            for label, ff in (('baseline', 'off'), ('+ feedforward', 'full'))]


def fig53_scenarios() -> list[Scenario]:
    """5.1.3: 25 g unmodelled payload; (a) picked up at 4 s with the links held at −45°,
    (b) carried through the 1 s swing; baseline / + feedforward / + feedforward + L1."""
    pick = waypoint_profile(0.0, ((0.5, -math.pi / 4, 1.5),))
    runs = []
    for label, ff, l1 in (('baseline', 'off', False), ('+ ff', 'full', False),
                          ('+ ff + L1', 'full', True)):
        runs.append(Scenario(f'5.3a pick-up, {label}', 9.0, pick, feedforward=ff, l1=l1,
                             payload_kg=PAYLOAD_KG, payload_time_s=4.0,
                             metric_window_s=(4.0, 9.0), sim_overrides=_THESIS_SIM,
                             gravity_reference=GRAVITY_REFERENCE))
        runs.append(Scenario(f'5.3b swing + payload, {label}', 8.0, swing_profile(5.0),
                             feedforward=ff, l1=l1, payload_kg=PAYLOAD_KG,
                             metric_window_s=(5.0, 8.0), sim_overrides=_THESIS_SIM,
                             gravity_reference=GRAVITY_REFERENCE))
    return runs


FLIGHT_TEST_PROFILE = ((2.0, -math.pi / 2, 1.0), (6.0, math.pi / 2, 1.0), (10.0, 0.0, 1.0))
#: The 5.2 trials' manipulator command (figs 5.4/5.7/5.10/5.13/5.16; both links, body-relative
#: rad, (t0 s, target, move s) cosine moves): hanging, fully forward (reaching horizontally,
#: the largest static moment) held 5 s, a 1 s swing to fully backward held 5 s, back to
#: hanging, forward again for 3 s, hanging at the end; 24 s.
TRIAL_PROFILE = ((2.0, -math.pi / 2, 1.0), (8.0, math.pi / 2, 1.0), (14.0, 0.0, 1.0),
                 (17.0, -math.pi / 2, 1.0), (20.0, 0.0, 1.0))
#: The last trial's faster manoeuvre (fig. 5.19, "high angular velocity and acceleration"):
#: after reaching forward, four full swings of 0.5 s each (peak link rate 9.9 rad/s, at the
#: servos' top speed; 1 s moves peak at 4.9), then hanging; 24 s.
FAST_TRIAL_PROFILE = ((2.0, -math.pi / 2, 1.0), (6.0, math.pi / 2, 0.5),
                      (9.0, -math.pi / 2, 0.5), (12.0, math.pi / 2, 0.5),
                      (15.0, -math.pi / 2, 0.5), (19.0, 0.0, 1.0))
TRIAL_S = 24.0
#: The 5.2 trials fly as the thesis did: "While the motion capture camera system can return
#: orientation of objects in the arena, these measurements were not used" (5.2.1). The
#: onboard attitude is the Crazyflie's sensfusion6 alone (gyro + accelerometer, Kp 0.4,
#: Ki 0.001, its defaults); the Vicon positions still correct the position filter.
NO_VICON_ATTITUDE = {'firmware': {'mocap_attitude_gain_1_s': 0.0, 'mahony_kp_1_s': 0.4,
                                  'mahony_ki_1_s2': 0.001}}


def flight_test_scenarios() -> list[Scenario]:
    """5.2 (figs 5.4–5.21) in simulation: geometric baseline holding 1 m above the origin,
    both links on the same command (:data:`TRIAL_PROFILE`, the last trial
    :data:`FAST_TRIAL_PROFILE`), fed by the radio-side graph (100 Hz logs, link latency), no
    Vicon attitude (:data:`NO_VICON_ATTITUDE`); baseline / static / full compensation,
    without and with a 25 g *modelled* payload, in the thesis' order."""
    runs = []
    for payload in (0.0, PAYLOAD_KG):
        for label, ff in (('baseline', 'off'), ('static', 'static'), ('full', 'full')):
            tag = 'payload' if payload else 'no payload'
            fast = payload and ff == 'full'
            prof = waypoint_profile(0.0, FAST_TRIAL_PROFILE if fast else TRIAL_PROFILE)
            runs.append(Scenario(f'5.2 flight, {label}, {tag}', TRIAL_S, prof,
                                 controller='geometric', setpoint='position', feedforward=ff,
                                 payload_kg=payload, modelled_payload_kg=payload, tap='logs',
                                 gravity_reference=GRAVITY_REFERENCE,
                                 sim_overrides=NO_VICON_ATTITUDE))
    return runs
