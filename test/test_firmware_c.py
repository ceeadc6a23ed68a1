"""The vehicle app's C law (firmware/src/law), built for the host, against the Python model.

Float32 bounds: the C computes in float32 as on the vehicle, the model in float64. One
operation rounds by 2^-24 ≈ 6e-8 relative; through the integrators and the trigonometry of
the position loop, measured over the 600 random cycles below: u_sq 4.0e-6, moments 1.4e-6,
integrators 2.6e-6 relative; attitude references 1.0e-5 relative to a 0.01 rad floor
(geometric R_d). The bound REL = 2e-5 plus absolute floors for values near zero (ABS_*):
a wrong sign, gain, clamp or schedule (errors of 1e-3 and more) fails, rounding passes.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from aerial_manipulator.firmware_app import claw
from aerial_manipulator.firmware_app.config_header import (config_values, header_values,
                                                           render_header)
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.firmware import Firmware
from aerial_manipulator.sim.firmware_c import CFirmware, law_cycle
from aerial_manipulator.model.rotation import euler_zyx_to_quat
from aerial_manipulator.vehicle_config import load_vehicle_config

REL = 2e-5          # relative, 10x the largest float32 drift measured over 600 cycles
ABS_NM = 1e-7       # N·m, moments near zero (k_p1 ~ 0.01 times a rad/s rounding of 1e-5)
ABS_RAD = 1e-6      # rad, references and integrators near zero
ABS_USQ = 2.0       # rad²/s², squared rotor speeds of ~1.5e6 (float32 ulp there is 0.125)


@pytest.fixture(scope='module')
def vcfg():
    return load_vehicle_config()


@pytest.fixture(scope='module')
def lib():
    return claw.load()


def test_generated_header_equals_the_yaml(vcfg, lib):
    """Every constant in the header, and in the compiled library, is the YAML's (as float32)."""
    want = config_values(vcfg)
    got = header_values(render_header(vcfg))
    assert set(got) == set(want)
    for name, values in want.items():
        np.testing.assert_allclose(got[name], values, rtol=1e-8, err_msg=name)
    p = claw.CController(lib).params
    np.testing.assert_allclose(list(p.k_p1), want['K_P1'], rtol=1e-7)
    np.testing.assert_allclose([v for row in p.mix_inv for v in row], want['MIX_INV'], rtol=1e-7)
    np.testing.assert_allclose(list(p.inertia), want['INERTIA'], rtol=1e-7)
    assert p.mass_kg == pytest.approx(vcfg.total_mass_kg, rel=1e-7)
    assert p.pos_every == 5


def test_changing_a_gain_in_the_yaml_changes_the_build(vcfg, tmp_path):
    import yaml
    data = yaml.safe_load(open(vcfg.source))
    data['baseline_pi']['k_p1'][1] = 0.02
    path = tmp_path / 'vehicle.yaml'
    path.write_text(yaml.safe_dump(data))
    changed = claw.CController(claw.load(path)).params
    assert changed.k_p1[1] == pytest.approx(0.02, rel=1e-7)
    assert claw.library_path(path) != claw.library_path()


def test_the_simulated_c_takes_the_loaded_config_with_its_overrides():
    """CFirmware builds the law from the VehicleConfig it is given (a mission's overrides
    included), not from the file the config came from."""
    over = load_vehicle_config(overrides={'manipulator': {'modelled_payload_kg': 0.025}})
    fw = CFirmware(over, load_sim_config())
    assert fw.claw.params.mass_kg == pytest.approx(over.total_mass_kg, rel=1e-7)
    assert over.total_mass_kg == pytest.approx(load_vehicle_config().total_mass_kg + 0.025)


def _pair(vcfg, controller):
    scfg = load_sim_config(overrides={'firmware': {'controller': controller}})
    return Firmware(vcfg, scfg), CFirmware(vcfg, scfg)


def _set_inputs(fw, rng_values):
    quat, pos, vel, gyro = rng_values
    x, y, z, w = quat
    fw.mahony.q = [w, x, y, z]
    fw.kalman.p, fw.kalman.v = list(pos), list(vel)
    fw.gyro = tuple(gyro)


def _random_inputs(rng):
    att = rng.uniform([-0.4, -0.4, -math.pi], [0.4, 0.4, math.pi])
    return (tuple(euler_zyx_to_quat(*att)), rng.uniform(-0.5, 0.5, 3) + (0, 0, 1),
            rng.uniform(-1.0, 1.0, 3), rng.uniform(-2.0, 2.0, 3))


def _assert_same(py, c, where):
    np.testing.assert_allclose(c.u_sq, py.u_sq, rtol=REL, atol=ABS_USQ, err_msg=where)
    np.testing.assert_allclose(c.moment, py.moment, rtol=REL, atol=ABS_NM, err_msg=where)
    assert c.thrust_n == pytest.approx(py.thrust_n, rel=REL, abs=1e-6), where
    np.testing.assert_allclose(c.attitude_ref, py.attitude_ref, rtol=REL, atol=ABS_RAD,
                               err_msg=where)
    for a, b in zip(c.integrators(), py.integrators()):
        np.testing.assert_allclose(a, b, rtol=REL, atol=ABS_RAD, err_msg=where)
    np.testing.assert_allclose(c.feedforward, py.feedforward, rtol=1e-7, atol=0, err_msg=where)


@pytest.mark.parametrize('controller', ['pi', 'geometric'])
def test_law_equals_the_model_on_random_states_and_setpoints(vcfg, controller):
    """300 cycles per controller: random estimates, setpoints (position / attitude /
    levelling), augmentation torques with gaps longer than their timeout; every output,
    integrator and the applied feedforward within the float32 bound."""
    rng = np.random.default_rng(17)
    py, c = _pair(vcfg, controller)
    for fw in (py, c):
        fw.arm(True)
    t = 0.0
    for k in range(300):
        t = round(t + 0.002, 6)
        if k % 60 == 0:                 # a new setpoint kind every 60 cycles
            kind = ('position', 'attitude', 'level', 'position', 'attitude')[k // 60]
            target = rng.uniform(-0.5, 0.5, 3) + (0, 0, 1)
            angles = rng.uniform(-0.3, 0.3, 3)
        values = _random_inputs(rng)
        torque = rng.uniform(-0.05, 0.05, 3)
        for fw in (py, c):
            if kind == 'position':
                fw.receive_position_setpoint(t, target, float(angles[2]))
            elif kind == 'attitude':
                fw.receive_attitude_setpoint(t, angles, float(target[2]))
            if k % 40 < 25:             # then 15 cycles (30 ms) without: held, then...
                fw.receive_augmentation(t, torque, 'ff' if k % 2 else 'l1')
            if kind == 'level':
                fw.state, fw._setpoint_time = 'levelling', t - 1.0
            _set_inputs(fw, values)
            fw.control(t)
        _assert_same(py, c, f'{controller} cycle {k} ({kind})')


def test_augmentation_drops_to_zero_after_the_timeout_as_the_model(vcfg):
    py, c = _pair(vcfg, 'pi')
    for fw in (py, c):
        fw.arm(True)
        fw.receive_position_setpoint(0.0, (0, 0, 1), 0.0)
        fw.receive_augmentation(0.0, (0.0, 0.03, 0.0), 'ff')
    applied = []
    for k in range(1, 80):
        t = round(k * 0.002, 6)
        for fw in (py, c):
            fw.receive_position_setpoint(t, (0, 0, 1), 0.0)
            fw.control(t)
        applied.append(c.augmentation[1])
        assert c.augmentation == pytest.approx(py.augmentation, abs=1e-9), t
    # held while t <= 0.1 s (timeout 0.1 s), zero after: 50 held cycles, then zeros
    assert applied[:50] == pytest.approx([0.03] * 50, rel=1e-7) and not any(applied[50:])


def test_law_equals_the_model_on_a_flown_scenario(vcfg, monkeypatch):
    """The thesis flight test (feedforward + L1, 25 g unknown payload) flown by the Python
    model; at each 500 Hz tick the C law is fed the same estimate, setpoint and torque."""
    from aerial_manipulator.nodes.mission import flight_test_scenario
    from aerial_manipulator.sim import scenarios, simulator
    worst = {'u_sq': 0.0, 'moment': 0.0, 'ticks': 0}

    class Shadowed(Firmware):
        def __init__(self, v, s):
            super().__init__(v, s)
            self.c = claw.CController(claw.load(v), s.firmware.controller,
                                      level_descent_m_s=s.firmware.level_descent_rate_m_s)

        def _reset_controllers(self):
            super()._reset_controllers()
            if hasattr(self, 'c'):
                self.c.reset()

        def _law(self, aug):
            out = law_cycle(self, self.c, aug)
            super()._law(aug)
            e = np.abs(np.subtract(out.u_sq, self.u_sq)) / (np.abs(self.u_sq) + 1e5)
            worst['u_sq'] = max(worst['u_sq'], float(e.max()))
            m = np.abs(np.subtract(out.moment, self.moment)).max()
            worst['moment'] = max(worst['moment'], float(m))
            worst['ticks'] += 1

    monkeypatch.setattr(simulator, 'make_firmware', lambda v, s, impl: Shadowed(v, s))
    traj = scenarios.run_scenario(vcfg, load_sim_config(),
                                  flight_test_scenario(duration_s=4.0, feedforward='full',
                                                       l1=True))
    print(f'\nflown scenario, C vs model: {worst}')
    assert not traj.diverged and worst['ticks'] == 2000
    assert worst['u_sq'] < REL, worst          # relative to the rotor command (+ 1e5 floor)
    assert worst['moment'] < 20 * ABS_NM, worst  # moments ~0.1 N·m: 2e-6 N·m is 2e-5 rel
