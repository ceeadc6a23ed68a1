"""Whole-vehicle inertia with the arm rigid (model.vehicle_inertia), against closed forms."""
import dataclasses
import math

import numpy as np
import pytest

from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import ArmParams, lump_payload
from aerial_manipulator.model.vehicle_inertia import static_arm_moment_nm, vehicle_inertia
from aerial_manipulator.vehicle_config import load_vehicle_config


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


@pytest.mark.parametrize('payload', [0.0, 0.025])
def test_hanging_arm_pitch_inertia_closed_form(cfg, payload):
    """Arm hanging, A at the airframe CoM: masses on the z axis at 0 (servos), −l_1 (link 1),
    −(l_a + l_2c) (link 2 + payload): I_yy = I_q + J_1 + J_2c + Σ m z² − M z_c²."""
    p = ArmParams.from_config(cfg)
    l2 = lump_payload(p, payload)
    m_q, m_s = cfg.quadrotor.mass_kg, cfg.manipulator.servo_mass_kg
    zs = np.array([0.0, 0.0, -p.link1_com_m, -(p.link1_length_m + l2.com_m)])
    ms = np.array([m_q, m_s, p.link1_mass_kg, l2.mass_kg])
    z_c = ms @ zs / ms.sum()
    want = (cfg.quadrotor.inertia_kg_m2.yy + p.link1_inertia_kg_m2 + l2.inertia_kg_m2
            + ms @ zs ** 2 - ms.sum() * z_c ** 2)
    inertia = vehicle_inertia(cfg, (0.0, 0.0), payload)
    assert inertia[1, 1] == pytest.approx(want, rel=1e-12)
    assert inertia[0, 0] == pytest.approx(want - cfg.quadrotor.inertia_kg_m2.yy
                                          + cfg.quadrotor.inertia_kg_m2.xx, rel=1e-12)
    assert inertia[2, 2] == pytest.approx(cfg.quadrotor.inertia_kg_m2.zz, rel=1e-12)


def test_values_for_this_build(cfg):
    """The numbers the retune uses: 5.94e-4 (2.2 I_yy) hanging, 1.61e-3 with 25 g."""
    assert vehicle_inertia(cfg)[1, 1] == pytest.approx(5.939e-4, rel=1e-3)
    assert vehicle_inertia(cfg, payload_kg=0.025)[1, 1] == pytest.approx(1.605e-3, rel=1e-3)


def test_straight_arm_pitch_inertia_is_pose_invariant_and_roll_drops_at_reach(cfg):
    """A straight arm (α = β) rotated about A at the CoM keeps every |r_i| and |r_c|, so I_yy
    does not change; reaching horizontally its masses lie on the x axis, so I_xx = I_q,xx."""
    hang = vehicle_inertia(cfg, (0.0, 0.0), 0.025)
    for a in (-math.pi / 2, -0.7, 0.4):
        assert vehicle_inertia(cfg, (a, a), 0.025)[1, 1] == pytest.approx(hang[1, 1], rel=1e-12)
    reach = vehicle_inertia(cfg, (-math.pi / 2, -math.pi / 2), 0.025)
    assert reach[0, 0] == pytest.approx(cfg.quadrotor.inertia_kg_m2.xx, rel=1e-12)
    assert reach[2, 2] == pytest.approx(hang[1, 1] - cfg.quadrotor.inertia_kg_m2.yy
                                        + cfg.quadrotor.inertia_kg_m2.zz,
                                        rel=1e-9)


def test_offset_base_and_static_moment(cfg):
    """A below the CoM: the servos' and arm's moments grow by their z offset (parallel axis);
    the static moment at full reach is g Σ m x = (m1 l1 + m2c la + m2c l2c) g."""
    off = dataclasses.replace(cfg, manipulator=dataclasses.replace(
        cfg.manipulator, base_offset_m=dataclasses.replace(cfg.manipulator.base_offset_m, z=-0.02)))
    assert vehicle_inertia(off)[1, 1] > vehicle_inertia(cfg)[1, 1] + 1e-6
    p = ArmParams.from_config(cfg)
    l2 = lump_payload(p, 0.025)
    want = 9.80665 * (p.link1_mass_kg * p.link1_com_m + l2.mass_kg * (p.link1_length_m + l2.com_m))
    assert static_arm_moment_nm(cfg, (-math.pi / 2, -math.pi / 2), 0.025) == pytest.approx(
        want, rel=1e-12)
    with pytest.raises(InputError, match='payload_kg'):
        vehicle_inertia(cfg, payload_kg=-0.1)
