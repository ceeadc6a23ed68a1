"""Vehicle config: the default build loads and meets the thesis' figures; bad configs name
the key."""
import copy
import math
import re

import numpy as np
import pytest
import yaml

from aerial_manipulator.errors import ConfigError
from aerial_manipulator.vehicle_config import (config_from_mapping, default_config_path,
                                               load_vehicle_config)

G = 9.80665


@pytest.fixture(scope='module')
def raw():
    return yaml.safe_load(default_config_path().read_text())


def test_default_config_loads():
    cfg = load_vehicle_config()
    assert cfg.schema_version == 1
    assert cfg.quadrotor.mass_kg > 0.0
    I = cfg.quadrotor.inertia_kg_m2.matrix()
    assert I[0, 2] == I[2, 0] == -cfg.quadrotor.inertia_kg_m2.xz
    assert np.linalg.eigvalsh(I).min() > 0.0
    assert cfg.feedforward.mode in ('off', 'static', 'full')


def test_thesis_thrust_figures():
    """Thesis 4.1: total thrust > 1.6 kg(f), thrust-to-weight > 7 before the manipulator."""
    q = load_vehicle_config().quadrotor
    total_n = 4 * q.thrust_coefficient_n_per_rad2_s2 * q.rotor_speed_max_rad_s ** 2
    assert total_n / G > 1.6
    assert total_n / (q.mass_kg * G) > 7.0
    assert q.battery.capacity_mah == 800.0 and q.battery.cells == 3


def test_overrides_apply():
    cfg = load_vehicle_config(overrides={'manipulator': {'modelled_payload_kg': 0.025}})
    assert cfg.manipulator.modelled_payload_kg == 0.025
    assert cfg.total_mass_kg == pytest.approx(load_vehicle_config().total_mass_kg + 0.025)


BAD = [
    ('NaN', {'quadrotor': {'mass_kg': math.nan}}, 'quadrotor.mass_kg', 'finite'),
    ('inf', {'servo': {'k_p_1_s2': math.inf}}, 'servo.k_p_1_s2', 'finite'),
    ('negative mass', {'manipulator': {'link1': {'mass_kg': -0.01}}},
     'manipulator.link1.mass_kg', '> 0'),
    ('unknown key', {'servo': {'k_viss_1_s': 3.0}}, 'servo.k_viss_1_s', 'unknown key'),
    ('wrong type', {'estimator': {'k_p_1_s': 'fast'}}, 'estimator.k_p_1_s',
     'expected a number'),
    ('bool as number', {'estimator': {'k_i_1_s2': True}}, 'estimator.k_i_1_s2',
     'expected a number'),
    ('unordered limits', {'manipulator': {'joint1_limits_rad': [1.0, -1.0]}},
     'manipulator.joint1_limits_rad', 'below upper'),
    ('wrong length', {'manipulator': {'joint2_limits_rad': [0.0]}},
     'manipulator.joint2_limits_rad', 'expected 2 values'),
    ('bad choice', {'feedforward': {'mode': 'dynamic'}}, 'feedforward.mode', 'one of'),
    ('com beyond link', {'manipulator': {'link2': {'com_distance_m': 0.5}}},
     'manipulator.link2.com_distance_m', 'exceeds'),
]


@pytest.mark.parametrize('name, override, key, why', BAD, ids=[b[0] for b in BAD])
def test_bad_config_names_the_key(name, override, key, why):
    with pytest.raises(ConfigError, match=re.escape(key) + r'.*' + re.escape(why)):
        load_vehicle_config(overrides=override)


@pytest.mark.parametrize('path', [('quadrotor', 'arm_length_m'), ('servo', 'k_vis_1_s'),
                                  ('manipulator', 'link2', 'inertia_com_kg_m2')])
def test_missing_key(raw, path):
    data = copy.deepcopy(raw)
    node = data
    for k in path[:-1]:
        node = node[k]
    del node[path[-1]]
    with pytest.raises(ConfigError, match=re.escape('.'.join(path)) + ': missing'):
        config_from_mapping(data)


def test_bad_yaml_and_nan_in_file(tmp_path):
    bad = tmp_path / 'broken.yaml'
    bad.write_text('quadrotor: [mass_kg: 0.2\n  servo: {')
    with pytest.raises(ConfigError, match='not valid YAML'):
        load_vehicle_config(bad)
    text = default_config_path().read_text().replace('k_vis_1_s: 28.0', 'k_vis_1_s: .nan')
    assert '.nan' in text
    nan_file = tmp_path / 'nan.yaml'
    nan_file.write_text(text)
    with pytest.raises(ConfigError, match=re.escape('servo.k_vis_1_s') + '.*finite'):
        load_vehicle_config(nan_file)
    with pytest.raises(ConfigError, match='cannot read'):
        load_vehicle_config(tmp_path / 'absent.yaml')
