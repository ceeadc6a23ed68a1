"""The thesis' flight test under the geometric baseline with an unmodelled payload, headless,
with the geometric form of the L1 (:mod:`aerial_manipulator.control.l1_geometric`).

:class:`GeometricL1Graph` is the :class:`~aerial_manipulator.sim.graph.InProcessGraph` (the
feedforward and the angular-acceleration filter, as there) with the geometric L1 in place of
the PI form: every tick it takes the body rates, the commanded moment minus the feedforward
applied with it (``control/moment`` − ``control/feedforward_applied``), and the tick's stamp;
the payload estimate (:mod:`aerial_manipulator.control.l1_geometric_payload`) takes the
pitch d̂, the feedforward's servo estimate and the pitch; with ``follow_payload`` the
feedforward's payload follows the modelled one plus the estimate, as ``feedforward_node``'s
``follow_payload_estimate`` does (:class:`~aerial_manipulator.control.l1_geometric_payload.
PayloadFollower`: while the 1-σ is below ``follow_max_sigma_kg``, slew-limited).

:func:`geometric_flight_scenario` is the flight test of
:func:`aerial_manipulator.sim.mission.flight_test_scenario` (position hold 1 m above the
origin, hang → fully forward → fully backward → hang, 1 s moves, 25 g at the tip unknown to
every controller) with ``controller='geometric'``; ``sim_node`` flies it as the mission
``flight_test_geometric``, tick for tick.
"""
from __future__ import annotations

import dataclasses

from aerial_manipulator.control.l1_geometric import GeometricL1
from aerial_manipulator.control.l1_geometric_payload import (GeometricPayloadEstimator,
                                                             PayloadFollower)
from aerial_manipulator.sim.graph import InProcessGraph
from aerial_manipulator.sim.scenarios import Scenario, run_scenario

#: Largest 1-σ of a payload estimate the feedforward follows, kg.
FOLLOW_MAX_SIGMA_KG = 0.005


class GeometricL1Graph(InProcessGraph):
    """Feedforward + angular acceleration + the geometric L1 on simulator data (module doc).
    ``l1=False`` runs the feedforward alone (the payload estimate then has no d̂)."""

    def __init__(self, vcfg, *, l1: bool = True, follow_payload: bool = False,
                 follow_max_sigma_kg: float = FOLLOW_MAX_SIGMA_KG, **kwargs) -> None:
        kwargs.pop('l1_inertia', None)
        super().__init__(vcfg, l1=False, **kwargs)
        self.gl1 = GeometricL1.from_config(vcfg) if l1 else None
        self.payload = GeometricPayloadEstimator(vcfg)
        self.follow_payload = bool(follow_payload)
        self.follower = PayloadFollower(vcfg.manipulator.modelled_payload_kg,
                                        max_sigma_kg=follow_max_sigma_kg)
        self.estimates: list[tuple[float, float | None, float | None]] = []

    def reset(self, arm_angles=(0.0, 0.0), gyro=(0.0, 0.0, 0.0)) -> None:
        super().reset(arm_angles, gyro)
        if self.gl1 is not None:
            self.gl1.reset()
        self.payload.reset()
        self.estimates = []

    def _tick(self, sim, tel, arm_command, dt, stamp) -> None:
        rate = self.accel.rate_estimate
        ff = self.ff.update(arm_command, tel.attitude[1], float(rate[1]),
                            float(self.accel.estimate[1]), dt, specific_force=tel.accel)
        if self.use_ff:
            self.u_ff = ff.torque_nm
            sim.set_augmentation((0.0, self.u_ff, 0.0), stamp, source='ff')
        if self.gl1 is None:
            return
        m, f = tel.moment, tel.feedforward
        u = self.gl1.update(round(stamp * 1e9), tel.gyro,
                            (m[0] - f[0], m[1] - f[1], m[2] - f[2]))
        self.u_l1 = (float(u[0]), float(u[1]), float(u[2]))
        sim.set_augmentation(self.u_l1, stamp, source='l1')
        est = self.payload.update(float(self.gl1.d_hat[1]), ff.body_angles, ff.body_rates,
                                  tel.attitude[1], f[1])
        self.estimates.append((stamp, est.mass_kg, est.sigma_kg))
        if self.follow_payload:
            self.ff.set_payload(self.follower.update(stamp, est.mass_kg, est.sigma_kg))


def geometric_flight_scenario(*, duration_s: float = 12.0, feedforward: str = 'off',
                              payload_kg: float | None = None, seed: int = 0) -> Scenario:
    """The flight test (module doc) under the geometric baseline; ``duration_s`` ≥ 4."""
    from aerial_manipulator.sim.mission import FLIGHT_TEST_PAYLOAD_KG, flight_test_scenario
    mass = FLIGHT_TEST_PAYLOAD_KG if payload_kg is None else payload_kg
    sc = flight_test_scenario(duration_s=duration_s, feedforward=feedforward, payload_kg=mass,
                              seed=seed)
    return dataclasses.replace(sc, controller='geometric', name=f'geometric, ff {feedforward}')


def run_geometric_flight(vcfg, scfg, sc: Scenario, *, l1: bool = True,
                         follow_payload: bool = False):
    """Fly ``sc`` with :class:`GeometricL1Graph`; returns (Trajectory, graph)."""
    made = []

    def factory(v, **kw):
        kw.pop('l1', None)     # the scenario's l1 names the PI form's
        made.append(GeometricL1Graph(v, l1=l1, follow_payload=follow_payload, **kw))
        return made[-1]

    traj = run_scenario(vcfg, scfg, sc, graph_factory=factory)
    return traj, made[0]
