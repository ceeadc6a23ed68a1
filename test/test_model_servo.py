"""Servo model (thesis 2.2.1): saturation limits, linear regime, rate independence, limits."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from aerial_manipulator.errors import InputError
from aerial_manipulator.model.servo import (ServoEstimator, ServoParams, ServoState,
                                            servo_acceleration)
from aerial_manipulator.vehicle_config import load_vehicle_config


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


@pytest.fixture(scope='module')
def params(cfg):
    return ServoParams.from_config(cfg.servo)


def run(est, commands_at, t_end, dt):
    """Step the estimator at a fixed dt; commands_at(t) gives the command held after t."""
    out = []
    for k in range(round(t_end / dt)):
        out.append(est.update(commands_at(k * dt), dt))
    return out


def test_large_step_reproduces_control_and_torque_saturation(cfg, params):
    est = ServoEstimator.from_config(cfg)
    lo, hi = cfg.manipulator.joint1_limits_rad
    est.reset((lo + 0.05, 0.0))
    first = est.update((hi, 0.0), 1e-7)
    assert first.accel[0] == pytest.approx(params.control_saturation_rad_s2, rel=1e-3)   # T_c
    states = run(est, lambda t: (hi, 0.0), 0.25, 1e-3)
    rates = [s.rate[0] for s in states]
    top = params.control_saturation_rad_s2 / params.k_vis_1_s
    assert max(rates) <= top + 1e-9                 # top speed T_c / k_vis never exceeded
    assert max(rates) > 0.95 * top
    # reverse at full speed: -k_vis*v - T_c is beyond T_a, so T_a binds
    v = est.state.rate[0]
    assert -params.k_vis_1_s * v - params.control_saturation_rad_s2 < \
        -params.torque_saturation_rad_s2
    braking = est.update((lo, 0.0), 1e-5)
    assert braking.accel[0] == pytest.approx(-params.torque_saturation_rad_s2, rel=1e-9)   # T_a


def test_small_step_matches_linear_second_order(cfg, params):
    """Unsaturated: α(t) of α̈ = −k_vis α̇ + k_p (α_d − α), integrated by scipy."""
    est = ServoEstimator.from_config(cfg)
    step = 0.1                                 # k_p * 0.1 = 40 < T_c: linear throughout
    states = run(est, lambda t: (step, -step), 0.4, 2e-3)
    kv, kp = params.k_vis_1_s, params.k_p_1_s2
    sol = solve_ivp(lambda t, x: [x[1], -kv * x[1] + kp * (step - x[0])], (0.0, 0.4),
                    [0.0, 0.0], t_eval=np.arange(1, 201) * 2e-3, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose([s.angle[0] for s in states], sol.y[0], atol=1e-9)
    np.testing.assert_allclose([s.angle[1] for s in states], -sol.y[0], atol=1e-9)
    np.testing.assert_allclose([s.rate[0] for s in states], sol.y[1], atol=1e-8)


@pytest.mark.parametrize('dt', [1e-2, 1e-3, 1e-4])
def test_rate_independence(cfg, dt):
    """Steps on a 10 ms grid sampled at 100 Hz, 1 kHz, 10 kHz agree with a fine reference."""
    def cmd(t):
        k = int(t * 100.0 + 1e-6) // 10   # command changes every 0.1 s
        return ((1.2, -0.8), (-0.9, 0.4), (0.1, 1.3), (0.0, 0.0))[k % 4]
    ref_est = ServoEstimator.from_config(cfg)
    ref = run(ref_est, cmd, 0.4, 1e-5)[99::100]      # reference at every 1 ms
    est = ServoEstimator.from_config(cfg)
    got = run(est, cmd, 0.4, dt)
    stride = round(dt / 1e-3) if dt >= 1e-3 else 1
    ref_at = ref[stride - 1::stride] if dt >= 1e-3 else ref
    got_at = got if dt >= 1e-3 else got[9::10]
    assert len(got_at) == len(ref_at)
    err = max(abs(g.angle[i] - r.angle[i]) for g, r in zip(got_at, ref_at) for i in (0, 1))
    rate_err = max(abs(g.rate[i] - r.rate[i]) for g, r in zip(got_at, ref_at) for i in (0, 1))
    print(f"dt={dt}: max angle error {err:.2e} rad, rate error {rate_err:.2e} rad/s")
    assert err < 2e-5
    assert rate_err < 2e-3


def test_joint_limits_are_stops(cfg):
    est = ServoEstimator.from_config(cfg)
    lo, hi = cfg.manipulator.joint2_limits_rad
    states = run(est, lambda t: (0.0, 10.0), 1.0, 2e-3)    # command far beyond the stop
    assert max(s.angle[1] for s in states) <= hi
    assert states[-1].angle[1] == pytest.approx(hi, abs=1e-6)
    assert states[-1].rate[1] == pytest.approx(0.0, abs=1e-6)
    assert states[-1].accel[1] == pytest.approx(0.0, abs=1e-6)


def test_servo_acceleration_matches_law(params):
    kv, kp, tc, ta = (params.k_vis_1_s, params.k_p_1_s2, params.control_saturation_rad_s2,
                      params.torque_saturation_rad_s2)
    rng = np.random.default_rng(3)
    for a, v, c in rng.uniform(-3, 3, (50, 3)) * [1.0, 5.0, 1.0]:
        expected = np.clip(-kv * v + np.clip(kp * (c - a), -tc, tc), -ta, ta)
        assert servo_acceleration(a, v, c, params) == pytest.approx(expected, abs=1e-12)


def test_bad_inputs(cfg):
    est = ServoEstimator.from_config(cfg)
    with pytest.raises(InputError, match='command'):
        est.update((math.nan, 0.0), 1e-3)
    with pytest.raises(InputError, match='command'):
        est.update((0.0,), 1e-3)
    with pytest.raises(InputError, match='dt'):
        est.update((0.0, 0.0), -1e-3)
    with pytest.raises(InputError, match='dt'):
        est.update((0.0, 0.0), math.inf)
    with pytest.raises(InputError, match=r'angles\[0\]'):
        est.reset((5.0, 0.0))
    with pytest.raises(InputError, match=r'limits\[1\]'):
        ServoEstimator(cfg.servo, ((-1.0, 1.0), (1.0, -1.0)))
    assert isinstance(est.state, ServoState)
    assert all(math.isfinite(x) for x in est.state.angle + est.state.rate + est.state.accel)
