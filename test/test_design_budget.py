"""Thrust-to-weight, hover throttle, flight time (thesis 4.1): closed forms and the thesis."""
import math

import pytest

from aerial_manipulator.design.budget import (
    THESIS_FLIGHT_TIME_S, PowerModel, budget_markdown, compute_budget)
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import GRAVITY_M_S2 as G
from aerial_manipulator.vehicle_config import load_vehicle_config

CFG = load_vehicle_config()


@pytest.fixture(scope='module')
def budget():
    return compute_budget(CFG, payload_kg=0.05)


def test_thrust_to_weight_agrees_with_thesis(budget):
    """Thesis 4.1: max thrust > 1.6 kg, T/W > 7 before the manipulator."""
    q = CFG.quadrotor
    t_max = 4 * q.thrust_coefficient_n_per_rad2_s2 * q.rotor_speed_max_rad_s ** 2
    assert budget.max_thrust_n == pytest.approx(t_max, rel=1e-12)
    assert t_max / G > 1.6
    alone = budget.case('airframe')
    assert alone.thrust_to_weight == pytest.approx(t_max / (q.mass_kg * G), rel=1e-12)
    assert alone.thrust_to_weight > 7.0
    m = CFG.manipulator
    arm_mass = q.mass_kg + m.servo_mass_kg + m.link1.mass_kg + m.link2.mass_kg
    with_arm = budget.case('with arm')
    assert with_arm.mass_kg == pytest.approx(arm_mass, rel=1e-12)
    assert with_arm.thrust_to_weight == pytest.approx(t_max / (arm_mass * G), rel=1e-12)
    loaded = budget.cases[2]
    assert loaded.thrust_to_weight == pytest.approx(t_max / ((arm_mass + 0.05) * G), rel=1e-12)
    assert alone.thrust_to_weight > with_arm.thrust_to_weight > loaded.thrust_to_weight


def test_hover_throttle(budget):
    q = CFG.quadrotor
    for c in budget.cases:
        assert c.hover_thrust_fraction == pytest.approx(1.0 / c.thrust_to_weight, rel=1e-12)
        speed = math.sqrt(c.hover_thrust_fraction)
        assert c.hover_speed_fraction == pytest.approx(speed, rel=1e-12)
        # four rotors at the hover speed carry the weight
        thrust = 4 * q.thrust_coefficient_n_per_rad2_s2 * c.hover_rotor_speed_rad_s ** 2
        assert thrust == pytest.approx(c.mass_kg * G, rel=1e-12)
    # thesis 4.1.2: on 3S, throttle above 2/3 only in bursts — hover stays well below
    assert budget.cases[2].hover_speed_fraction < 2.0 / 3.0


def test_power_model_closed_form():
    p = PowerModel()
    area = math.pi * 0.127 ** 2 / 4
    t = 0.65
    assert p.ideal_power_w(t) == pytest.approx(t ** 1.5 / math.sqrt(2 * 1.225 * area), rel=1e-12)
    assert p.ideal_power_w(t) == pytest.approx(2.98, abs=0.01)
    total = 4 * t
    expected = 4 * p.ideal_power_w(t) / (0.45 * 0.65 * 0.92) + 1.0
    assert p.battery_power_w(total) == pytest.approx(expected, rel=1e-12)
    # induced power grows as T^1.5: doubling the thrust costs 2^1.5
    assert p.ideal_power_w(2 * t) / p.ideal_power_w(t) == pytest.approx(2 ** 1.5, rel=1e-12)


def test_flight_time_near_thesis(budget):
    """Thesis 4.1.4: ~10 min at a steady hover on 800 mAh 3S. Band ±30 %: the overall
    efficiency FM·η_motor·η_ESC of such small rotors is only known to about that (FM 0.4–0.6),
    and the thesis does not say whether its figure is with the arm, so both must fall in it."""
    b = CFG.quadrotor.battery
    energy = b.capacity_mah / 1000 * 3600 * b.nominal_voltage_v * b.usable_fraction
    assert budget.usable_energy_j == pytest.approx(energy, rel=1e-12)
    for c in budget.cases[:2]:
        assert c.flight_time_s == pytest.approx(energy / c.battery_power_w, rel=1e-12)
        assert 0.7 * THESIS_FLIGHT_TIME_S <= c.flight_time_s <= 1.3 * THESIS_FLIGHT_TIME_S
        assert c.battery_current_a == pytest.approx(c.battery_power_w / 11.1, rel=1e-12)
    assert budget.case('airframe').flight_time_s > budget.case('with arm').flight_time_s
    # the loaded vehicle flies shorter by (m / m_arm)^1.5 on the rotor share of the power
    p = budget.power_model
    arm, loaded = budget.cases[1], budget.cases[2]
    rotor_ratio = (loaded.battery_power_w - p.avionics_power_w) / (arm.battery_power_w
                                                                  - p.avionics_power_w)
    assert rotor_ratio == pytest.approx((loaded.mass_kg / arm.mass_kg) ** 1.5, rel=1e-12)


def test_markdown_names_thesis_numbers(budget):
    text = budget_markdown(budget)
    assert '| with arm |' in text and 'T/W > 7' in text and '~10 min' in text
    assert f'{budget.case("airframe").thrust_to_weight:.2f}' in text


def test_bad_inputs():
    with pytest.raises(InputError, match='payload_kg'):
        compute_budget(CFG, payload_kg=-0.1)
    with pytest.raises(InputError, match='figure_of_merit'):
        PowerModel(figure_of_merit=1.2)
    with pytest.raises(InputError, match='avionics_power_w'):
        PowerModel(avionics_power_w=-1.0)
