"""Fault cases in closed-loop simulation, each with a stated pass criterion.

ROS-free: the :class:`~aerial_manipulator.sim.simulator.Simulator` (plant, firmware with its
supervisor, sensors, radio) and the :class:`~aerial_manipulator.sim.graph.InProcessGraph`
(feedforward, angular-acceleration filter, L1 — the classes the nodes run), flown tick by
tick by :func:`fly`, which records the firmware's state at every 500 Hz control tick and
applies the fault :class:`Event` s of a case at their sim times. :func:`run_cases` runs every
case of :data:`CASES` and returns a :class:`FaultResult` per case: what was injected, the
criterion, the measured figures and whether they pass. Deterministic (fixed seeds).

The nominal flight (:func:`manoeuvre`): PI baseline holding (0, 0, 1) m with position
setpoints at 100 Hz, both links on one command — hanging, fully forward (−π/2) at 0.5 s,
a 1 s swing to fully backward at 3.0 s, back to hanging at 5.5 s — with full feedforward and
L1 on pitch, the graph co-located with the vehicle (``tap='vehicle'``).

Mocap loss: the ground's policy is :class:`~aerial_manipulator.sim.failsafe.MocapFailsafe`
(hold 1 s, then a controlled landing); the cases below show why and that the firmware flies it.

Over 400 lines: the runner and the eleven cases, each case a short function beside the criterion
it states.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np

from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.sim.failsafe import MocapFailsafe, StopSetpoints
from aerial_manipulator.sim.graph import InProcessGraph
from aerial_manipulator.sim.firmware import Firmware
from aerial_manipulator.sim.scenarios import waypoint_profile
from aerial_manipulator.sim.simulator import Simulator

HOLD_M = (0.0, 0.0, 1.0)
#: Arm moves of the nominal manoeuvre: (start s, target rad, duration s), both links.
MANOEUVRE = ((0.5, -math.pi / 2, 1.0), (3.0, math.pi / 2, 1.0), (5.5, 0.0, 1.0))


def manoeuvre(t: float) -> tuple[float, float]:
    """Arm command (rad, body-relative, both links) of the nominal flight at ``t`` s."""
    return _MANOEUVRE(t)


_MANOEUVRE = waypoint_profile(0.0, MANOEUVRE)


# ------------------------------------------------------------------------------- runner
class Event(NamedTuple):
    """A fault at ``time_s`` (sim s): ``apply(flight)`` changes the running :class:`Flight`."""

    time_s: float
    what: str
    apply: Callable[['Flight'], None]


def stop_source(source: str) -> Callable[['Flight'], None]:
    """Event action: the ground stops sending augmentation ``source`` ('ff' or 'l1') — its
    node died. The firmware holds the last value until ``augmentation_timeout_s``."""
    def apply(flight: 'Flight') -> None:
        if source == 'l1':
            flight.graph.l1 = None
        else:
            flight.graph.use_ff = False
    return apply


def set_payload(kg: float) -> Callable[['Flight'], None]:
    """Event action: the physical tip payload becomes ``kg`` (picked up / released)."""
    return lambda flight: flight.sim.set_payload(kg)


@dataclass
class Record:
    """One row per 500 Hz control tick: t s; truth position m and velocity m/s (world),
    roll/pitch/yaw rad; firmware moment (baseline + augmentation), augmentation and its
    feedforward part, N·m (body); thrust N; supervisor state; arm command and physical
    angles rad (body-relative); servo torques N·m; L1 σ̂ on pitch N·m (0 when off)."""

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    rpy: np.ndarray
    moment: np.ndarray
    augmentation: np.ndarray
    feedforward: np.ndarray
    thrust: np.ndarray
    state: list
    arm_command: np.ndarray
    arm_angles: np.ndarray
    servo_torque: np.ndarray
    sigma_pitch: np.ndarray

    def window(self, lo: float, hi: float = math.inf) -> np.ndarray:
        """Boolean mask of the rows with lo ≤ t ≤ hi."""
        return (self.t >= lo - 1e-9) & (self.t <= hi + 1e-9)


@dataclass
class Flight:
    """The running simulation a fault :class:`Event` acts on."""

    sim: Simulator
    graph: InProcessGraph
    failsafe: MocapFailsafe | StopSetpoints | None = None
    rows: list = field(default_factory=list)
    disarmed_s: float | None = None


def fly(vcfg, scfg, *, duration_s: float, arm: Callable = manoeuvre,
        feedforward: str = 'full', l1: bool = True, events=(), payload_kg: float = 0.0,
        failsafe: MocapFailsafe | StopSetpoints | None = None, plant_vcfg=None, seed: int = 0) -> Record:
    """Fly ``duration_s`` s from a hover at :data:`HOLD_M` with ``events`` applied.

    ``plant_vcfg``: a different vehicle build for the physics only (the firmware keeps
    ``vcfg``'s numbers: e.g. a sagging battery it does not know of). ``failsafe``: the
    ground's mocap-loss policy decides the position setpoints (default: always the hold).
    """
    sim = Simulator(plant_vcfg or vcfg, scfg, seed=seed, payload_kg=payload_kg)
    if plant_vcfg is not None:      # the firmware keeps believing in vcfg's build
        sim.firmware = Firmware(vcfg, scfg)
    m = vcfg.manipulator
    lo, hi = zip(m.joint1_limits_rad, m.joint2_limits_rad)
    sim.reset(airborne=True, position=HOLD_M, arm_angles=np.clip(arm(0.0), lo, hi))
    graph = InProcessGraph(vcfg, feedforward=feedforward, l1=l1)
    graph.reset(sim.plant.joint_angles())
    flight = Flight(sim, graph, failsafe)
    if failsafe is not None:
        failsafe.on_pose(0.0)      # the hover starts with a fresh feed
    pending = sorted(events, key=lambda e: e.time_s)
    tel = sim.firmware.telemetry(0.0)
    for k in range(0, round(duration_s / sim.dt), 2):
        t = sim.time_s
        while pending and t >= pending[0].time_s - 1e-9:
            pending.pop(0).apply(flight)
        cmd = arm(t)
        if k % 10 == 0:
            sim.set_arm_command(cmd, t)
            _send_setpoint(flight, t, tel)
        out = sim.step(2)
        if failsafe is not None and out.mocap:
            failsafe.on_pose(sim.time_s)
        tel = out.logs[-1] if out.logs else tel
        graph.process(sim, out, cmd)
        flight.rows.append(_row(sim, graph, cmd))
    return _record(flight.rows)


def _send_setpoint(flight: Flight, t: float, tel) -> None:
    target = HOLD_M
    if flight.failsafe is not None:
        target = flight.failsafe.target(t, HOLD_M, tel.position, tel.velocity)
    if target is not None:
        flight.sim.set_position_setpoint(target, 0.0, t)
    elif flight.failsafe.state == 'landed' and flight.disarmed_s is None:
        flight.sim.arm(False)
        flight.disarmed_s = t


def _row(sim: Simulator, graph: InProcessGraph, cmd) -> tuple:
    g, fw = sim.ground_truth(), sim.firmware
    sigma = float(graph.l1.disturbance_torque_nm[1]) if graph.l1 is not None else 0.0
    return (g.stamp, g.position, g.velocity, quat_to_euler_zyx(g.quaternion), fw.moment,
            fw.augmentation, fw.feedforward, fw.thrust_n, fw.state, tuple(cmd), g.arm_angles,
            sim.plant.joint_torques(), sigma)


def _record(rows: list) -> Record:
    cols = list(zip(*rows))
    arr = [None if i == 8 else np.asarray(c, dtype=float) for i, c in enumerate(cols)]
    return Record(arr[0], arr[1], arr[2], arr[3], arr[4], arr[5], arr[6], arr[7],
                  list(cols[8]), arr[9], arr[10], arr[11], arr[12])


def with_mocap_dropout(scfg, start_s: float, duration_s: float):
    """``scfg`` with one Vicon dropout window [start, start + duration) s."""
    return dataclasses.replace(scfg, mocap=dataclasses.replace(
        scfg.mocap, dropout_starts_s=(float(start_s),), dropout_durations_s=(float(duration_s),)))


# -------------------------------------------------------------------------------- cases
class Check(NamedTuple):
    """One pass criterion: ``value`` (measured) ``op`` ('<=' or '>=') ``limit``, in ``unit``."""

    name: str
    value: float
    op: str
    limit: float
    unit: str = ''

    @property
    def ok(self) -> bool:
        return self.value <= self.limit if self.op == '<=' else self.value >= self.limit

    def __str__(self) -> str:
        return f'{self.name} {self.value:.4g} {self.op} {self.limit:g} {self.unit}'.rstrip()


@dataclass(frozen=True)
class FaultResult:
    """A fault case's outcome: what was tried, what happened, and the criterion checks."""

    name: str
    injected: str
    outcome: str
    checks: tuple
    test: str

    @property
    def passed(self) -> bool:
        """Every check holds; a result without checks has shown nothing and does not pass."""
        return bool(self.checks) and all(c.ok for c in self.checks)


def _deg(x) -> float:
    return float(np.degrees(x))


def _hover(t: float) -> tuple[float, float]:
    return 0.0, 0.0


def _touchdown(rec: Record, gear_m: float):
    """(time s, true descent speed m/s just before) of the first ground contact, or None."""
    on = np.nonzero(rec.position[:, 2] < gear_m + 0.01)[0]
    if len(on) == 0 or on[0] == 0:
        return None
    return float(rec.t[on[0]]), float(-rec.velocity[on[0] - 1, 2])


DROPOUT_START_S, DROPOUT_S = 3.0, 7.0


def case_mocap_dropout_landing(vcfg, scfg) -> FaultResult:
    """7 s Vicon dropout mid-hover with the ground's :class:`MocapFailsafe`."""
    fs = MocapFailsafe()
    rec = fly(vcfg, with_mocap_dropout(scfg, DROPOUT_START_S, DROPOUT_S), duration_s=12.0,
              arm=_hover, failsafe=fs)
    gear = scfg.physics.landing_gear_height_m
    td_t, td_v = _touchdown(rec, gear) or (math.inf, math.inf)
    w = rec.window(DROPOUT_START_S, td_t)
    drift = float(np.max(np.linalg.norm(rec.position[w, :2], axis=1)))
    start = (fs.landing_started_s or math.inf) - DROPOUT_START_S
    checks = (Check('landing starts after loss', start, '<=', fs.p.hold_s + 0.05, 's'),
              Check('peak tilt until touchdown', _deg(np.max(np.abs(rec.rpy[w, :2]))), '<=',
                    2.0, 'deg'),
              Check('horizontal drift until touchdown', drift, '<=', 0.10, 'm'),
              Check('touchdown descent speed', td_v, '<=', 0.5, 'm/s'),
              Check('disarmed after touchdown', (fs.landed_s or math.inf) - td_t, '<=', 1.0,
                    's'),
              Check('final height above gear', abs(rec.position[-1, 2] - gear), '<=', 0.01,
                    'm'))
    return FaultResult(
        'Vicon dropout 7 s mid-hover, failsafe', f'no poses for {DROPOUT_S:g} s from '
        f'{DROPOUT_START_S:g} s (hover at 1 m, arm hanging)',
        f'holds {fs.p.hold_s:g} s, lands at {fs.p.land_rate_m_s:g} m/s on dead reckoning: '
        f'touchdown {td_t - DROPOUT_START_S:.2f} s after the loss at {td_v:.2f} m/s, drift '
        f'{drift:.3f} m, disarmed', checks, 'test_faults_sim.py::test_mocap_dropout_lands')


def case_mocap_short_dropout(vcfg, scfg) -> FaultResult:
    """A dropout shorter than the hold time: the vehicle holds on dead reckoning."""
    fs = MocapFailsafe()
    rec = fly(vcfg, with_mocap_dropout(scfg, DROPOUT_START_S, 0.8), duration_s=6.0,
              arm=_hover, failsafe=fs)
    err = float(np.max(np.linalg.norm(rec.position - HOLD_M, axis=1)[rec.window(2.0)]))
    checks = (Check('landings started', float(fs.landing_started_s is not None), '<=', 0.0),
              Check('position error', err, '<=', 0.02, 'm'),
              Check('peak tilt', _deg(np.max(np.abs(rec.rpy[:, :2]))), '<=', 1.0, 'deg'))
    return FaultResult('Vicon dropout 0.8 s (< hold time)', 'no poses for 0.8 s mid-hover',
                       f'holds on dead reckoning, peak position error {err:.4f} m, resumes',
                       checks, 'test_faults_sim.py::test_short_dropout_holds')


def case_mocap_dead_reckoning(vcfg, scfg) -> FaultResult:
    """Why the failsafe lands: 7 s of dead reckoning, no failsafe (reference, not a policy)."""
    rec = fly(vcfg, with_mocap_dropout(scfg, DROPOUT_START_S, DROPOUT_S), duration_s=10.0,
              arm=_hover)
    w = rec.window(DROPOUT_START_S)
    dz = float(HOLD_M[2] - np.min(rec.position[w, 2]))
    predicted = 0.5 * abs(scfg.imu.accel_bias_m_s2[2]) * DROPOUT_S ** 2
    checks = (Check('altitude lost / ½·b_z·t²', dz / predicted, '>=', 0.7),
              Check('altitude lost / ½·b_z·t²', dz / predicted, '<=', 1.3),
              Check('peak tilt', _deg(np.max(np.abs(rec.rpy[w, :2]))), '<=', 1.0, 'deg'))
    return FaultResult(
        'Vicon dropout 7 s, hold only (no failsafe)', 'no poses for 7 s, target held',
        f'attitude held; dead reckoning loses {dz:.2f} m of altitude (½·b·t² = '
        f'{predicted:.2f} m): holding a long dropout is unsafe', checks,
        'test_faults_sim.py::test_dead_reckoning_drift_is_the_accelerometer_bias')


def case_mocap_stop_setpoints(vcfg, scfg) -> FaultResult:
    """The bridge's former policy (now :class:`MocapFailsafe`): setpoints stop 0.3 s after
    the feed; the supervisor acts."""
    rec = fly(vcfg, with_mocap_dropout(scfg, DROPOUT_START_S, DROPOUT_S), duration_s=8.0,
              arm=_hover, failsafe=StopSetpoints())
    td_t, td_v = _touchdown(rec, scfg.physics.landing_gear_height_m) or (math.nan, 0.0)
    checks = (Check('touchdown descent speed', td_v, '>=', 2.0, 'm/s'),)
    return FaultResult(
        'Vicon dropout, setpoints stopped (bridge_node\'s former policy)', 'no poses; setpoints stop '
        'after odom_timeout_s 0.3 s', f'supervisor levels at 0.5 s, motors off at 2 s in '
        f'mid-air: falls, touchdown at {td_v:.1f} m/s — unsafe, use MocapFailsafe', checks,
        'test_faults_sim.py::test_stopping_setpoints_drops_the_vehicle')


STEP_SLACK_NM = 1e-3   # baseline's own change over one tick, allowed on top of a removal
#: Bound on any tick-to-tick change of the pitch moment after a source is lost, in units of
#: the removed torque (plus STEP_SLACK_NM): the drop itself, and the graph's reaction to it
#: (the angular-acceleration estimate sees the step, the full feedforward's M·θ̈ term follows).
SPIKE_FACTOR = 2.0


def case_servo_saturation(vcfg, scfg) -> FaultResult:
    """Full-range steps commanded to ±3 rad (beyond the ±1.745 rad stops) vs to the stops."""
    lim = vcfg.manipulator.joint1_limits_rad[1]

    def steps(amp):
        return lambda t: (0.0, 0.0) if t < 1.0 or t >= 5.0 else \
            ((-amp, -amp) if t < 3.0 else (amp, amp))
    over = fly(vcfg, scfg, duration_s=7.0, arm=steps(3.0))
    at = fly(vcfg, scfg, duration_s=7.0, arm=steps(lim))
    diff = float(max(np.max(np.abs(over.rpy - at.rpy)), np.max(np.abs(over.moment - at.moment))))
    beyond = float(np.max(np.abs(over.arm_angles)) - lim)
    tau = float(np.max(np.abs(over.servo_torque)))
    peak = float(np.max(np.abs(over.moment[:, 1])))
    checks = (Check('max |difference| to commands at the stops', diff, '<=', 1e-12),
                Check('joint beyond its stop', beyond, '<=', 0.01, 'rad'),
                Check('servo torque / limit', tau / vcfg.servo.torque_limit_nm, '<=', 1.0),
                Check('peak pitch moment', peak, '<=', 0.1, 'N·m'),
                Check('peak pitch', _deg(np.max(np.abs(over.rpy[:, 1]))), '<=', 30.0, 'deg'))
    return FaultResult(
        'Servo saturation', 'arm commands ±3 rad (stops ±1.745 rad), full-range steps',
        f'clamped at the stops (run identical to commands at the stops, max diff {diff:.1e}); '
        f'servo torque {tau:.3f} N·m, peak pitch moment {peak:.3f} N·m', checks,
        'test_faults_sim.py::test_servo_commands_beyond_the_stops_are_clamped')


def case_battery_sag(vcfg, scfg) -> FaultResult:
    """Thrust limit −20 % (rotor speed limit × √0.8), unknown to the firmware."""
    q = vcfg.quadrotor
    sag = dataclasses.replace(vcfg, quadrotor=dataclasses.replace(
        q, rotor_speed_max_rad_s=q.rotor_speed_max_rad_s * math.sqrt(0.8)))
    nominal = fly(vcfg, scfg, duration_s=7.0)
    sagged = fly(vcfg, scfg, duration_s=7.0, plant_vcfg=sag)
    limit_n = 4.0 * q.thrust_coefficient_n_per_rad2_s2 * sag.quadrotor.rotor_speed_max_rad_s ** 2
    use = float(np.max(sagged.thrust)) / limit_n
    diff = float(np.max(np.abs(sagged.rpy - nominal.rpy)))
    checks = (Check('peak thrust / sagged limit', use, '<=', 0.5),
              Check('max |attitude difference| to nominal', diff, '<=', 1e-3, 'rad'))
    return FaultResult(
        'Battery sag', 'thrust limit −20 % (rotor speed limit × √0.8), firmware unaware',
        f'manoeuvre uses {use:.0%} of the sagged limit ({limit_n:.1f} N): flown as nominal '
        f'(attitude difference {diff:.1e} rad)', checks,
        'test_faults_sim.py::test_battery_sag_keeps_thrust_margin')


def case_payload(vcfg, scfg, *, kg: float = 0.010, angle_rad: float = 0.0) -> FaultResult:
    """A payload picked up at 2 s and released at 5 s, ff + L1, links held at ``angle``."""
    arm = waypoint_profile(0.0, ((0.2, angle_rad, 1.0),))
    rec = fly(vcfg, scfg, duration_s=9.0, arm=arm, events=(
        Event(2.0, 'pick up', set_payload(kg)), Event(5.0, 'release', set_payload(0.0))))
    peak = _deg(np.max(np.abs(rec.rpy[rec.window(2.0), 1])))
    tail = rec.window(8.0)
    sigma = float(abs(np.mean(rec.sigma_pitch[tail])))
    err = float(np.max(np.linalg.norm(rec.position - HOLD_M, axis=1)))
    checks = (Check('peak pitch', peak, '<=', 15.0, 'deg'),
              Check('|mean σ̂| over the last second', sigma, '<=', 5e-4, 'N·m'),
              Check('final |pitch|', _deg(abs(rec.rpy[-1, 1])), '<=', 0.2, 'deg'),
              Check('peak position error', err, '<=', 0.15, 'm'))
    deg = math.degrees(angle_rad)
    return FaultResult(
        f'Payload {kg * 1e3:.0f} g picked up and released, links at {deg:.0f}°',
        f'{kg * 1e3:.0f} g at the tip at 2 s, dropped at 5 s (unmodelled), ff + L1',
        f'peak pitch {peak:.1f}°, L1 σ̂ back to {sigma * 1e3:.2f} mN·m, position error '
        f'{err:.3f} m', checks, 'test_faults_sim.py::test_payload_pick_up_and_release'
        if kg <= 0.010 else 'test_faults_sim.py::test_thesis_payload_pick_up')


def _source_loss(vcfg, scfg, source: str, t_kill: float) -> FaultResult:
    rec = fly(vcfg, scfg, duration_s=8.0, events=(Event(t_kill, 'stop', stop_source(source)),))
    ref = fly(vcfg, scfg, duration_s=8.0, l1=source != 'l1',
              feedforward='off' if source == 'ff' else 'full')
    part = rec.feedforward[:, 1] if source == 'ff' else \
        rec.augmentation[:, 1] - rec.feedforward[:, 1]
    after = np.nonzero(rec.window(t_kill) & (part == 0.0))[0]
    i = int(after[0]) if len(after) else len(rec.t) - 1
    step = float(abs(rec.moment[i, 1] - rec.moment[i - 1, 1]))
    w = rec.window(t_kill)
    largest = float(np.max(np.abs(np.diff(rec.moment[:, 1]))[w[1:]]))
    removed = abs(part[i - 1])
    peak, peak_ref = (_deg(np.max(np.abs(r.rpy[w, 1]))) for r in (rec, ref))
    timeout = scfg.firmware.augmentation_timeout_s
    checks = (Check('zero after loss', rec.t[i] - t_kill, '<=',
                    timeout + scfg.radio.latency_s + 0.01, 's'),
              Check('step at the timeout − |last value|', step - removed, '<=',
                    STEP_SLACK_NM, 'N·m'),
              Check(f'largest tick-to-tick change after the loss − {SPIKE_FACTOR:g} × |last '
                    'value|', largest - SPIKE_FACTOR * removed, '<=', STEP_SLACK_NM, 'N·m'),
              Check('peak pitch − never-had-it run', peak - 1.1 * peak_ref, '<=', 0.5, 'deg'),
              Check('final position error', float(np.linalg.norm(rec.position[-1] - HOLD_M)),
                    '<=', 0.1, 'm'))
    rest = 'baseline + L1' if source == 'ff' else 'baseline + feedforward'
    node = 'feedforward_node' if source == 'ff' else 'l1_node'
    return FaultResult(
        f'{node} output stops mid-manoeuvre (headless)', f'{source} not sent after '
        f'{t_kill:g} s', f'zero {rec.t[i] - t_kill:.3f} s later; one step of {step:.4f} N·m '
        f'(= last value {removed:.4f}), largest change after {largest:.4f}; continues on '
        f'{rest}: peak pitch {peak:.1f}° (run without it: {peak_ref:.1f}°)', checks,
        f'test_faults_sim.py::test_{source}_loss_times_out_to_baseline' if t_kill > 3.0
        else 'test_faults_sim.py::test_ff_loss_with_arm_extended')


def case_l1_loss(vcfg, scfg) -> FaultResult:
    """L1 stops mid-swing (3.5 s)."""
    return _source_loss(vcfg, scfg, 'l1', 3.5)


def case_ff_loss(vcfg, scfg) -> FaultResult:
    """Feedforward stops mid-swing (3.5 s)."""
    return _source_loss(vcfg, scfg, 'ff', 3.5)


def case_ff_loss_arm_extended(vcfg, scfg) -> FaultResult:
    """Feedforward stops with the arm held fully forward (2.0 s: its largest steady value,
    the arm's gravity moment)."""
    return _source_loss(vcfg, scfg, 'ff', 2.0)


def case_thesis_payload(vcfg, scfg) -> FaultResult:
    """The thesis' 25 g picked up with the links at −45° (5.3a). The unmodelled weight pulls
    the vehicle down by Δm g / (m k_P,z) before the position integrator acts
    (:func:`~aerial_manipulator.control.sizing.height_sag_m`): 5.8 cm with k_P,z = 16, inside
    the 0.15 m bound (k_P,z = 4 would sag 23 cm)."""
    return case_payload(vcfg, scfg, kg=0.025, angle_rad=-math.pi / 4)


CASES = (case_mocap_dropout_landing, case_mocap_short_dropout, case_mocap_dead_reckoning,
         case_mocap_stop_setpoints, case_servo_saturation, case_battery_sag, case_payload,
         case_thesis_payload, case_l1_loss, case_ff_loss, case_ff_loss_arm_extended)


def run_cases(vcfg, scfg, cases=CASES) -> list[FaultResult]:
    """Run ``cases`` (default all of :data:`CASES`) and return their results."""
    return [case(vcfg, scfg) for case in cases]
