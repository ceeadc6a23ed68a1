"""The URDF of the vehicle and arm, parsed by yourdfpy: its numbers are the config's."""
import math

import numpy as np
import pytest
import yourdfpy

from aerial_manipulator.lab.urdf import build_urdf, installed_urdf_path
from aerial_manipulator.vehicle_config import load_vehicle_config
from conftest import REPO


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


@pytest.fixture(scope='module')
def robot(tmp_path_factory, cfg):
    path = tmp_path_factory.mktemp('urdf') / 'am.urdf'
    path.write_text(build_urdf(cfg))
    return yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)


def test_shipped_urdf_is_the_generated_one(cfg):
    """urdf/aerial_manipulator.urdf (installed under share/) equals the generator's output
    for config/vehicle.yaml: `python -m aerial_manipulator.lab.urdf > urdf/aerial_manipulator.urdf`."""
    assert installed_urdf_path() == REPO / 'urdf' / 'aerial_manipulator.urdf'
    assert installed_urdf_path().read_text() == build_urdf(cfg)


def test_links_masses_and_inertias_equal_the_config(robot, cfg):
    q, m = cfg.quadrotor, cfg.manipulator
    links = robot.link_map
    assert set(links) == {'base_link', 'servos', 'link1', 'link2_base', 'link2', 'payload'}
    base = links['base_link'].inertial
    assert base.mass == q.mass_kg
    np.testing.assert_array_equal(base.inertia, q.inertia_kg_m2.matrix())
    assert links['servos'].inertial.mass == m.servo_mass_kg
    for name, link in (('link1', m.link1), ('link2', m.link2)):
        inertial = links[name].inertial
        assert inertial.mass == link.mass_kg
        np.testing.assert_array_equal(inertial.origin[:3, 3], (0.0, 0.0, -link.com_distance_m))
        assert inertial.inertia[0, 0] == inertial.inertia[1, 1] == link.inertia_com_kg_m2
    total = sum(lk.inertial.mass for lk in links.values() if lk.inertial is not None)
    assert total == pytest.approx(cfg.total_mass_kg, abs=1e-12)


def test_joints_names_axes_and_limits_equal_the_config(robot, cfg):
    m, s = cfg.manipulator, cfg.servo
    assert robot.actuated_joint_names == ['joint1', 'joint2']   # arm/joint_states' names
    for name, lim in (('joint1', m.joint1_limits_rad), ('joint2', m.joint2_limits_rad)):
        j = robot.joint_map[name]
        assert j.type == 'revolute'
        np.testing.assert_array_equal(j.axis, (0.0, 1.0, 0.0))
        assert (j.limit.lower, j.limit.upper) == tuple(lim)
        assert j.limit.effort == s.torque_limit_nm
        assert j.limit.velocity == pytest.approx(s.control_saturation_rad_s2 / s.k_vis_1_s)
    np.testing.assert_array_equal(robot.joint_map['link2_level'].origin[:3, 3],
                                  (0.0, 0.0, -m.link1.length_m))


@pytest.mark.parametrize('alpha, beta', [(0.0, 0.0), (0.6, -0.3), (-1.2, 1.0)])
def test_body_relative_joint_angles_place_the_tip_as_the_arm_model(robot, cfg, alpha, beta):
    """joint1 = α, joint2 = β, both body-relative (the mimic joint levels link 2's base):
    tip at A + l_a(−sin α, −cos α) + l_b(−sin β, −cos β) in (x, z) of base_link, the
    convention of model.manipulator."""
    m = cfg.manipulator
    robot.update_cfg({'joint1': alpha, 'joint2': beta})
    tip = robot.get_transform('payload', 'base_link')[:3, 3]
    la, lb = m.link1.length_m, m.link2.length_m
    want = (m.base_offset_m.x - la * math.sin(alpha) - lb * math.sin(beta), 0.0,
            m.base_offset_m.z - la * math.cos(alpha) - lb * math.cos(beta))
    np.testing.assert_allclose(tip, want, atol=1e-12)
