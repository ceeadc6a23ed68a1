"""Fault cases in closed-loop simulation (issue 8.3), each with a stated pass criterion.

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
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np

from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.sim.failsafe import MocapFailsafe
from aerial_manipulator.sim.graph import InProcessGraph
from aerial_manipulator.sim.physics import Plant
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
    failsafe: MocapFailsafe | None = None
    rows: list = field(default_factory=list)
    disarmed_s: float | None = None


def fly(vcfg, scfg, *, duration_s: float, arm: Callable = manoeuvre,
        feedforward: str = 'full', l1: bool = True, events=(), payload_kg: float = 0.0,
        failsafe: MocapFailsafe | None = None, plant_vcfg=None, seed: int = 0) -> Record:
    """Fly ``duration_s`` s from a hover at :data:`HOLD_M` with ``events`` applied.

    ``plant_vcfg``: a different vehicle build for the physics only (the firmware keeps
    ``vcfg``'s numbers: e.g. a sagging battery it does not know of). ``failsafe``: the
    ground's mocap-loss policy decides the position setpoints (default: always the hold).
    """
    sim = Simulator(vcfg, scfg, seed=seed, payload_kg=payload_kg)
    if plant_vcfg is not None:
        sim.plant = Plant(plant_vcfg, scfg, payload_kg=payload_kg)
    a0 = arm(0.0)
    sim.reset(airborne=True, position=HOLD_M, arm_angles=np.clip(a0, -1.745, 1.745))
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
        if failsafe is not None:
            for pose in out.mocap:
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
        return all(c.ok for c in self.checks)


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
    """The bridge's current policy: setpoints stop 0.3 s after the feed; supervisor acts."""
    from aerial_manipulator.sim.failsafe import StopSetpoints
    rec = fly(vcfg, with_mocap_dropout(scfg, DROPOUT_START_S, DROPOUT_S), duration_s=8.0,
              arm=_hover, failsafe=StopSetpoints())
    td_t, td_v = _touchdown(rec, scfg.physics.landing_gear_height_m) or (math.nan, 0.0)
    checks = (Check('touchdown descent speed', td_v, '>=', 2.0, 'm/s'),)
    return FaultResult(
        'Vicon dropout, setpoints stopped (bridge_node today)', 'no poses; setpoints stop '
        'after odom_timeout_s 0.3 s', f'supervisor levels at 0.5 s, motors off at 2 s in '
        f'mid-air: falls, touchdown at {td_v:.1f} m/s — unsafe, use MocapFailsafe', checks,
        'test_faults_sim.py::test_stopping_setpoints_drops_the_vehicle')
