"""The committed tune against its design basis (control.sizing), computed from the config."""
import math

import pytest

from aerial_manipulator.control.sizing import (CLAMP_MARGIN, RATE_CROSSOVER_RAD_S,
                                               design_inertia, integrator_authority_nm,
                                               loop_margins, rate_integral_limit,
                                               worst_static_moment_nm)
from aerial_manipulator.model.vehicle_inertia import vehicle_inertia
from aerial_manipulator.vehicle_config import load_vehicle_config


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


def test_rate_gains_are_designed_on_the_whole_vehicle_inertia(cfg):
    """k_P1 = J · 20 rad/s on roll/pitch with J the whole vehicle (arm hanging), to the
    yaml's rounding; the airframe alone would give 2.2× less."""
    j = design_inertia(cfg)
    b = cfg.baseline_pi
    for i in (0, 1):
        assert b.k_p1[i] == pytest.approx(j[i] * RATE_CROSSOVER_RAD_S, rel=0.01)
        assert b.k_i1[i] / b.k_p1[i] == pytest.approx(3.7, rel=0.01)
    assert j[1] / cfg.quadrotor.inertia_kg_m2.yy == pytest.approx(2.2, abs=0.01)


def test_loop_margins_of_the_committed_tune(cfg):
    """Pitch (arm hanging): PM ≥ 35° and delay margin ≥ 30 ms with the 25 ms motor lag;
    still ≥ 20° with an unmodelled 25 g payload and on roll with the arm reaching (where the
    airframe-only tune had PM ≈ 0 with the payload)."""
    b, tau = cfg.baseline_pi, cfg.quadrotor.motor_time_constant_s
    gains = (b.k_p1[1], b.k_i1[1], b.k_p2[1], b.k_i2[1])
    hang = loop_margins(design_inertia(cfg)[1], *gains, tau_s=tau)
    assert hang['phase_margin_deg'] >= 35.0 and hang['delay_margin_s'] >= 0.030
    assert 15.0 < hang['crossover_rad_s'] < 25.0
    heavy = loop_margins(vehicle_inertia(cfg, payload_kg=0.025)[1, 1], *gains, tau_s=tau)
    assert heavy['phase_margin_deg'] >= 20.0
    reach = vehicle_inertia(cfg, (-math.pi / 2, -math.pi / 2))[0, 0]
    roll = loop_margins(reach, b.k_p1[0], b.k_i1[0], b.k_p2[0], b.k_i2[0], tau_s=tau)
    assert roll['phase_margin_deg'] >= 20.0
    old = loop_margins(vehicle_inertia(cfg, payload_kg=0.025)[1, 1], 0.0054, 0.02, 4.5, 4.0,
                       tau_s=tau)
    assert old['phase_margin_deg'] < 5.0


def test_clamps_hold_the_worst_static_moment_with_margin(cfg):
    """The rate-integral clamp is the sized one (to 1 %), and the integrators can hold
    1.5× the arm + 25 g at full reach (0.0787 N·m)."""
    assert worst_static_moment_nm(cfg) == pytest.approx(0.0787, abs=2e-4)
    for i in (0, 1):
        assert cfg.baseline_pi.rate_integral_limit[i] == pytest.approx(
            rate_integral_limit(cfg, i), rel=0.01)
    assert integrator_authority_nm(cfg) >= 0.99 * CLAMP_MARGIN * worst_static_moment_nm(cfg)


def test_geometric_gains_on_the_whole_vehicle_inertia(cfg):
    """Roll K_R/J = 120 s⁻², K_Ω/J = 25 s⁻¹ and pitch 218, 45.5 on the whole-vehicle inertia
    (to the yaml's rounding); pitch PM ≥ 35° with delay margin ≥ 15 ms, roll with the arm
    reaching (J = 2.7e-4) PM ≥ 30°."""
    from aerial_manipulator.control.sizing import geometric_margins
    j = design_inertia(cfg)
    g, tau = cfg.geometric, cfg.quadrotor.motor_time_constant_s
    assert g.k_r_nm_per_rad[0] / j[0] == pytest.approx(120.0, rel=0.01)
    assert g.k_omega_nm_s_per_rad[0] / j[0] == pytest.approx(25.0, rel=0.01)
    assert g.k_r_nm_per_rad[1] / j[1] == pytest.approx(218.0, rel=0.01)
    assert g.k_omega_nm_s_per_rad[1] / j[1] == pytest.approx(45.5, rel=0.01)
    pitch = geometric_margins(j[1], g.k_r_nm_per_rad[1], g.k_omega_nm_s_per_rad[1], tau_s=tau)
    assert pitch['phase_margin_deg'] >= 35.0 and pitch['delay_margin_s'] >= 0.015
    reach = vehicle_inertia(cfg, (-math.pi / 2, -math.pi / 2))[0, 0]
    roll = geometric_margins(reach, g.k_r_nm_per_rad[0], g.k_omega_nm_s_per_rad[0], tau_s=tau)
    assert roll['phase_margin_deg'] >= 30.0


def test_modelled_payload_rescales_the_geometric_gains(cfg):
    """With 25 g modelled, GeometricController.from_config scales K_x, K_v by the mass
    (0.289 / 0.264 kg) and K_R by the design inertia (pitch 1.605e-3 / 5.94e-4 = 2.70), K_Ω
    kept; the pitch loop on that inertia then has PM 28.0° and a 26.3 ms delay margin
    (bounds ≥ 25°, ≥ 19 ms: the no-payload design's delay margin). Without a payload the
    gains are the yaml's."""
    import dataclasses
    from aerial_manipulator.control.geometric import GeometricController
    from aerial_manipulator.control.sizing import geometric_margins, modelled_payload_scale
    pay = dataclasses.replace(cfg, manipulator=dataclasses.replace(
        cfg.manipulator, modelled_payload_kg=0.025))
    m_ratio, j_ratio = modelled_payload_scale(pay)
    assert m_ratio == pytest.approx(pay.total_mass_kg / cfg.total_mass_kg, rel=1e-12)
    assert j_ratio[1] == pytest.approx(design_inertia(pay)[1] / design_inertia(cfg)[1], rel=1e-12)
    g = cfg.geometric
    bare, heavy = GeometricController.from_config(cfg).gains, GeometricController.from_config(pay).gains
    assert bare.k_r.tolist() == list(g.k_r_nm_per_rad) and bare.k_x.tolist() == list(g.k_x_n_per_m)
    assert heavy.k_x.tolist() == pytest.approx([k * m_ratio for k in g.k_x_n_per_m])
    assert heavy.k_r.tolist() == pytest.approx([k * r for k, r in zip(g.k_r_nm_per_rad, j_ratio)])
    assert heavy.k_omega.tolist() == list(g.k_omega_nm_s_per_rad)
    m = geometric_margins(design_inertia(pay)[1], heavy.k_r[1], heavy.k_omega[1],
                          tau_s=cfg.quadrotor.motor_time_constant_s)
    assert m['phase_margin_deg'] >= 25.0 and m['delay_margin_s'] >= 0.019, m


def test_position_z_integral_holds_the_design_payload_with_margin(cfg):
    """m k_I,z L_z = 0.40 N ≥ 1.5 × the 25 g payload's weight (0.245 N): the clamp is not
    what lets an unmodelled payload sag (its integration band is, see the report)."""
    from aerial_manipulator.control.sizing import DESIGN_PAYLOAD_KG, position_integral_authority_n
    assert position_integral_authority_n(cfg) >= CLAMP_MARGIN * DESIGN_PAYLOAD_KG * 9.80665


def test_height_margins_match_the_closed_form_of_a_pd_loop():
    """With k_I = 0, no lag and no delay, L = (k_D s + k_P)/s²: |L(jω)| = 1 at
    ω_c² = (k_D² + √(k_D⁴ + 4 k_P²))/2 and PM = atan(k_D ω_c / k_P)."""
    from aerial_manipulator.control.sizing import height_margins
    kp, kd = 16.0, 7.2
    wc = math.sqrt((kd ** 2 + math.sqrt(kd ** 4 + 4.0 * kp ** 2)) / 2.0)
    m = height_margins(kp, 0.0, kd, tau_s=0.0, delay_s=0.0)
    assert m['crossover_rad_s'] == pytest.approx(wc, rel=1e-3)
    assert m['phase_margin_deg'] == pytest.approx(math.degrees(math.atan(kd * wc / kp)),
                                                  abs=0.05)
    # a delay costs ω_c d of phase at the same crossover
    d = height_margins(kp, 0.0, kd, tau_s=0.0, delay_s=0.01)
    assert d['phase_margin_deg'] == pytest.approx(m['phase_margin_deg']
                                                  - math.degrees(wc * 0.01), abs=0.05)


def test_height_loop_of_the_committed_tune(cfg):
    """z: crossover 7.3 rad/s, PM 56°, delay margin 134 ms with the 25 ms motor lag and
    15 ms of mocap + loop delay; an unmodelled 25 g sags it 5.8 cm (k_P,z = 4 gave 23 cm,
    and the thesis' pick-up then left the fault case's 0.15 m bound). Kept: PM ≥ 45°, delay
    margin ≥ 5× the delay, sag ≤ 0.1 m."""
    from aerial_manipulator.control.sizing import HEIGHT_DELAY_S, height_margins, height_sag_m
    p = cfg.position_pi
    m = height_margins(p.k_p_1_s2[2], p.k_i_1_s3[2], p.k_d_1_s[2],
                       tau_s=cfg.quadrotor.motor_time_constant_s)
    assert m['phase_margin_deg'] >= 45.0
    assert m['delay_margin_s'] >= 5.0 * HEIGHT_DELAY_S
    assert height_sag_m(cfg) <= 0.1
    assert height_sag_m(cfg, 0.0) == 0.0
