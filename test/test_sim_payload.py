"""Pick-up and release at run time: the hover thrust changes by m_p·g.

Flown with ``controller: geometric``: the PI cascade with today's vehicle.yaml tune goes into a
growing roll oscillation ~3 s after a 25 g pick-up with the arm hanging (the payload 0.22 m
below A multiplies the roll inertia by ~5; reported to the gains' owner). The property tested
here is the plant's (mass change → thrust change), so any stable hover serves; the geometric
law has no integrator, so the vehicle sags (~0.1 m per 25 g) and settles at that height.
"""
import numpy as np
import pytest

from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.simulator import Simulator
from aerial_manipulator.vehicle_config import load_vehicle_config

G = 9.80665


def _mean_rotor_thrust(sim, seconds):
    """Mean physical rotor thrust (N) while holding 1 m, arm hanging."""
    total = []
    for _ in range(round(seconds / 0.01)):
        sim.set_position_setpoint((0.0, 0.0, 1.0), 0.0, sim.time_s)
        for _ in range(10):
            sim.step()
            total.append(sim.plant.thrust_n())
    return float(np.mean(total))


@pytest.mark.parametrize('payload_kg', [0.025, 0.06])
def test_pickup_changes_hover_thrust_by_its_weight(payload_kg):
    """Tolerance 1 % of m_p·g (mean over 1.5 s after 3 s of settling)."""
    vcfg = load_vehicle_config()
    sim = Simulator(vcfg, load_sim_config(overrides={'firmware': {'controller': 'geometric'}}),
                    seed=1)
    sim.reset(airborne=True)
    _mean_rotor_thrust(sim, 1.0)
    before = _mean_rotor_thrust(sim, 1.5)
    assert before == pytest.approx(vcfg.total_mass_kg * G, rel=2e-3)
    sim.set_payload(payload_kg)
    _mean_rotor_thrust(sim, 3.0)
    after = _mean_rotor_thrust(sim, 1.5)
    assert after - before == pytest.approx(payload_kg * G, rel=0.01)
    sim.set_payload(0.0)                                    # release
    _mean_rotor_thrust(sim, 3.0)
    assert _mean_rotor_thrust(sim, 1.5) == pytest.approx(before, rel=2e-3)


def test_payload_mass_is_the_tip_point_mass():
    sim = Simulator(load_vehicle_config(), load_sim_config(), payload_kg=0.01)
    m = sim.plant.model
    assert m.body('payload').mass[0] == pytest.approx(0.01)
    sim.set_payload(0.03)
    assert m.body('payload').mass[0] == pytest.approx(0.03)
    assert m.body_subtreemass[m.body('airframe').id] == pytest.approx(
        0.03 + sum(m.body_mass[1:4]))
