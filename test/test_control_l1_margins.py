"""Robustness of the committed L1 design (control.l1_margins): the loop broken at u_a with the
motor lag, the inertia range and the in-vehicle graph's latency, and the analysis checked
against the closed loop's eigenvalues."""
import pytest

from aerial_manipulator.control.l1 import L1Augmentation
from aerial_manipulator.control.l1_margins import closed_loop_stable, l1_loop_margins
from aerial_manipulator.control.pi_baseline import PIGains
from aerial_manipulator.model.vehicle_inertia import vehicle_inertia
from aerial_manipulator.vehicle_config import load_vehicle_config

GRAPH_DELAY_S = 0.002       # in-vehicle graph: the augmentation enters at the next 500 Hz tick


@pytest.fixture(scope='module')
def setup():
    cfg = load_vehicle_config()
    design = L1Augmentation.from_config(cfg).axes['pitch'].design
    gains = PIGains.from_config(cfg).axis(1)
    return cfg, design, gains, cfg.quadrotor.motor_time_constant_s


@pytest.mark.parametrize('payload, least_ms', [(0.0, 10.0), (0.010, 25.0), (0.025, 25.0)])
def test_delay_margin_over_the_payload_range(setup, payload, least_ms):
    """Measured: 11.8 ms (no payload, PM 20°), 30 ms (10 g), 32 ms (25 g), beyond the 2 ms
    graph latency and with the 25 ms motor lag in the plant. Kept: 10 / 25 / 25 ms."""
    cfg, design, gains, tau = setup
    j = vehicle_inertia(cfg, payload_kg=payload)[1, 1]
    m = l1_loop_margins(design, j, gains, tau_s=tau, delay_s=GRAPH_DELAY_S, points=1500)
    print(f'payload {payload * 1e3:.0f} g: {m}')
    assert m['stable']
    assert m['delay_margin_s'] * 1e3 >= least_ms
    assert m['phase_margin_deg'] >= 15.0


def test_margin_agrees_with_closed_loop_eigenvalues(setup):
    """The frequency-domain delay margin brackets the whole-sample delay at which the
    closed loop's eigenvalues leave the unit circle (no payload)."""
    cfg, design, gains, tau = setup
    j = vehicle_inertia(cfg)[1, 1]
    dm = l1_loop_margins(design, j, gains, tau_s=tau, points=1500)['delay_margin_s']
    k = int(dm / design.t_s)
    assert closed_loop_stable(design, j, gains, tau_s=tau, delay_samples=k - 1)
    assert not closed_loop_stable(design, j, gains, tau_s=tau, delay_samples=k + 2)


def test_thesis_design_basis_fails_with_10_g(setup):
    """J_0 = the airframe's I_yy with the former 30 rad/s filter: unstable with 10 g hanging
    (the simulator lost control there), while the committed design keeps 25 ms."""
    cfg, _, gains, tau = setup
    old = load_vehicle_config(overrides={'l1': {'filter_bandwidth_rad_s': 30.0}})
    design = L1Augmentation.from_config(old, inertia='airframe').axes['pitch'].design
    j = vehicle_inertia(cfg, payload_kg=0.010)[1, 1]
    assert not closed_loop_stable(design, j, gains, tau_s=tau, delay_samples=1)


def _margin_at_bridge_rate(cfg, gains, tau, payload_kg, **l1):
    """Delay margin (s) of the pitch L1 sampled at the bridge's 10 ms log period."""
    over = load_vehicle_config(overrides={'l1': {**l1, 'adaptation_period_s': 0.01}})
    design = L1Augmentation.from_config(over).axes['pitch'].design
    j = vehicle_inertia(cfg, payload_kg=payload_kg)[1, 1]
    m = l1_loop_margins(design, j, gains, tau_s=tau, points=600)
    assert m['stable']
    return m['delay_margin_s']


def test_behind_the_bridge_the_committed_filter_has_no_margin_without_payload(setup):
    """Sampled at the bridge's 100 Hz the committed filter (50 rad/s, n 3) keeps 12.4 ms with
    no payload: less than one log period plus the link both ways, so behind the bridge the
    loop is lost (l1_node's docstring). The off-board filter l1_node documents (30 rad/s,
    n 3) keeps 201 ms there and the committed design's 30.6 ms with 25 g. Kept: < 15 ms;
    > 100 ms and > 25 ms."""
    cfg, _, gains, tau = setup
    committed = {'filter_bandwidth_rad_s': cfg.l1.filter_bandwidth_rad_s,
                 'filter_order': cfg.l1.filter_order}
    offboard = {'filter_bandwidth_rad_s': 30.0, 'filter_order': 3}
    assert _margin_at_bridge_rate(cfg, gains, tau, 0.0, **committed) < 0.015
    assert _margin_at_bridge_rate(cfg, gains, tau, 0.0, **offboard) > 0.100
    assert _margin_at_bridge_rate(cfg, gains, tau, 0.025, **offboard) > 0.025
