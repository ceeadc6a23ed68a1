"""The 2-link arm (thesis 2.2.2) against a point-mass Lagrangian built here from positions."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import (ArmModel, ArmParams, body_angles,
                                                  inertial_angles, lump_payload)
from aerial_manipulator.vehicle_config import load_vehicle_config

G = 9.80665


@pytest.fixture(scope='module')
def params():
    return ArmParams.from_config(load_vehicle_config())


def unit(a):
    """Direction of a link at angle a from the downward vertical, (x, z)."""
    return np.array([-math.sin(a), -math.cos(a)])


def unit_dot(a, a_dot):
    return a_dot * np.array([-math.cos(a), math.sin(a)])


class Reference:
    """Lagrangian of link 1, link 2 (each a rigid body: CoM + own inertia) and a *separate*
    point payload at link 2's tip, in globally defined angles q = (α, β). Nothing lumped."""

    def __init__(self, p: ArmParams, payload_kg: float):
        self.p, self.mp = p, payload_kg

    def kinetic(self, q, qd):
        p, (a, b), (ad, bd) = self.p, q, qd
        v1 = p.link1_com_m * unit_dot(a, ad)
        vb = p.link1_length_m * unit_dot(a, ad)
        v2 = vb + p.link2_com_m * unit_dot(b, bd)
        vp = vb + p.link2_length_m * unit_dot(b, bd)
        return 0.5 * (p.link1_mass_kg * v1 @ v1 + p.link1_inertia_kg_m2 * ad * ad
                      + p.link2_mass_kg * v2 @ v2 + p.link2_inertia_kg_m2 * bd * bd
                      + self.mp * vp @ vp)

    def potential(self, q):
        p, (a, b) = self.p, q
        z1 = p.link1_com_m * unit(a)[1]
        zb = p.link1_length_m * unit(a)[1]
        z2 = zb + p.link2_com_m * unit(b)[1]
        zp = zb + p.link2_length_m * unit(b)[1]
        return G * (p.link1_mass_kg * z1 + p.link2_mass_kg * z2 + self.mp * zp)

    def mass_matrix(self, q):
        """KE is quadratic in q̇: polarisation gives M exactly."""
        e = np.eye(2)
        M = np.diag([2 * self.kinetic(q, e[i]) for i in range(2)])
        M[0, 1] = M[1, 0] = self.kinetic(q, e[0] + e[1]) - M[0, 0] / 2 - M[1, 1] / 2
        return M

    def gravity(self, q, h=1e-6):
        q = np.asarray(q, float)
        return np.array([(self.potential(q + h * e) - self.potential(q - h * e)) / (2 * h)
                         for e in np.eye(2)])

    def velocity_terms(self, q, qd, h=1e-6):
        """Ṁ q̇ − ∂KE/∂q, the terms C(q, q̇) q̇ must equal (central differences)."""
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        m_dot = (self.mass_matrix(q + h * qd) - self.mass_matrix(q - h * qd)) / (2 * h)
        dk = np.array([(self.kinetic(q + h * e, qd) - self.kinetic(q - h * e, qd)) / (2 * h)
                       for e in np.eye(2)])
        return m_dot @ qd - dk


@pytest.mark.parametrize('payload', [0.0, 0.01, 0.05])
def test_lumped_model_equals_point_mass_lagrangian(params, payload):
    arm, ref = ArmModel(params, payload), Reference(params, payload)
    rng = np.random.default_rng(8)
    for q, qd in zip(rng.uniform(-math.pi, math.pi, (25, 2)), rng.normal(0, 5, (25, 2))):
        np.testing.assert_allclose(arm.mass_matrix(*q), ref.mass_matrix(q), rtol=1e-12,
                                   atol=1e-16)
        np.testing.assert_allclose(arm.gravity_vector(*q), ref.gravity(q), rtol=1e-7,
                                   atol=1e-10)
        np.testing.assert_allclose(arm.coriolis_matrix(*q, *qd) @ qd,
                                   ref.velocity_terms(q, qd), rtol=1e-6, atol=1e-9)
        energy = ref.kinetic(q, qd) + ref.potential(q)
        assert arm.energy(*q, *qd) == pytest.approx(energy, rel=1e-12, abs=1e-15)


def test_printed_slips_would_fail(params):
    """The thesis' J_2c = J_2 + m_p l_b² and M(2,2) with J_1 about A disagree with the
    reference Lagrangian by exactly the derived amounts."""
    mp = 0.03
    ref = Reference(params, mp).mass_matrix((0.4, -0.2))
    lumped = lump_payload(params, mp)
    printed_j2c = params.link2_inertia_kg_m2 + mp * params.link2_length_m ** 2
    printed_m33 = lumped.mass_kg * lumped.com_m ** 2 + printed_j2c
    excess = lumped.mass_kg * lumped.com_m ** 2 - params.link2_mass_kg * params.link2_com_m ** 2
    assert printed_m33 - ref[1, 1] == pytest.approx(excess, rel=1e-9)
    assert excess > 0.2 * ref[1, 1]
    j1_about_a = params.link1_inertia_kg_m2 + params.link1_mass_kg * params.link1_com_m ** 2
    printed_m22 = (params.link1_mass_kg * params.link1_com_m ** 2
                   + lumped.mass_kg * params.link1_length_m ** 2 + j1_about_a)
    assert printed_m22 - ref[0, 0] == pytest.approx(
        params.link1_mass_kg * params.link1_com_m ** 2, rel=1e-9)
    assert printed_m22 - ref[0, 0] > 0.05 * ref[0, 0]


def test_mass_matrix_spd_and_passivity(params):
    rng = np.random.default_rng(9)
    for (a, b), (ad, bd), mp in zip(rng.uniform(-4, 4, (200, 2)), rng.normal(0, 8, (200, 2)),
                                    rng.uniform(0, 0.2, 200)):
        arm = ArmModel(params, mp)
        M = arm.mass_matrix(a, b)
        assert M[0, 1] == M[1, 0]
        assert np.linalg.eigvalsh(M).min() > 0.0
        h = 1e-6
        m_dot = (arm.mass_matrix(a + h * ad, b + h * bd)
                 - arm.mass_matrix(a - h * ad, b - h * bd)) / (2 * h)
        N = m_dot - 2 * arm.coriolis_matrix(a, b, ad, bd)
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-7 * np.abs(N).max() + 1e-15)


def test_unforced_swing_conserves_energy(params):
    arm = ArmModel(params, 0.02)

    def rhs(t, y):
        acc = arm.forward_dynamics(y[0], y[1], y[2], y[3], 0.0, 0.0)
        return [y[2], y[3], acc[0], acc[1]]
    y0 = [1.2, -0.6, 0.0, 3.0]
    sol = solve_ivp(rhs, (0.0, 2.0), y0, method='DOP853', rtol=1e-11, atol=1e-12,
                    dense_output=True)
    energies = np.array([arm.energy(*sol.sol(t)) for t in np.linspace(0, 2.0, 201)])
    kinetic_scale = abs(arm.energy(*y0) - arm.energy(y0[0], y0[1], 0.0, 0.0))
    angles = sol.y[:2]
    assert np.ptp(angles[1]) > 1.0                       # it really swings
    assert np.ptp(energies) < 1e-8 * kinetic_scale + 1e-14
    # and a damped swing must lose energy (the check can fail)
    damped = solve_ivp(lambda t, y: [y[2], y[3], *arm.forward_dynamics(
        y[0], y[1], y[2], y[3], -1e-4 * y[2], -1e-4 * y[3])], (0.0, 2.0), y0, rtol=1e-10)
    assert arm.energy(*damped.y[:, -1]) < energies[0] - 100 * np.ptp(energies)


@pytest.mark.parametrize('payload', [0.0, 0.03])
def test_reaction_of_held_horizontal_arm_is_its_gravity_moment(params, payload):
    arm = ArmModel(params, payload)
    forward = (-math.pi / 2, -math.pi / 2)
    x1 = params.link1_com_m
    x2 = params.link1_length_m + params.link2_com_m
    xp = params.link1_length_m + params.link2_length_m
    moment = G * (params.link1_mass_kg * x1 + params.link2_mass_kg * x2 + payload * xp)
    tau_m = arm.reaction_torque(*forward, 0.0, 0.0, 0.0, 0.0)
    assert tau_m == pytest.approx(moment, rel=1e-12)
    assert tau_m > 0.0                                  # nose down (+y_B)
    t1, t2 = arm.joint_torques(*forward, 0.0, 0.0, 0.0, 0.0)
    assert t1 < 0.0 and t2 < 0.0
    backward = arm.reaction_torque(math.pi / 2, math.pi / 2, 0.0, 0.0, 0.0, 0.0)
    assert backward == pytest.approx(-moment, rel=1e-12)
    assert arm.tip_position(*forward) == pytest.approx((xp, 0.0), abs=1e-15)


def test_torques_and_forward_dynamics_are_inverse(params):
    arm = ArmModel(params, 0.015)
    q, qd, qdd = (0.3, -1.1), (2.0, -0.5), (10.0, -30.0)
    t1, t2 = arm.joint_torques(*q, *qd, *qdd)
    M, C, Gv = arm.mass_matrix(*q), arm.coriolis_matrix(*q, *qd), arm.gravity_vector(*q)
    np.testing.assert_allclose([t1, t2], M @ qdd + C @ qd + Gv, rtol=1e-12)
    np.testing.assert_allclose(arm.forward_dynamics(*q, *qd, t1, t2), qdd, rtol=1e-10)
    assert arm.joint_torques(*q, *qd, *qdd, gravity_only=True) == pytest.approx(tuple(Gv))


def test_angle_conventions_and_bad_payload(params):
    assert inertial_angles((0.2, -0.4), 0.1) == pytest.approx((0.3, -0.3))
    assert body_angles(inertial_angles((0.2, -0.4), 0.1), 0.1) == pytest.approx((0.2, -0.4))
    with pytest.raises(InputError, match='payload_kg'):
        ArmModel(params, -0.01)
    with pytest.raises(InputError, match='payload_kg'):
        ArmModel(params, math.nan)
    arm = ArmModel(params, 0.02)
    before = arm.mass_matrix(0.1, 0.2)
    with pytest.raises(InputError, match='payload_kg'):
        arm.set_payload(-1.0)
    assert arm.payload_kg == 0.02                      # a rejected payload changes nothing
    np.testing.assert_array_equal(arm.mass_matrix(0.1, 0.2), before)
