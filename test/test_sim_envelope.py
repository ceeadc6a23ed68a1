"""The flight envelope's corners: zero payload with a slow swing is inside for every
configuration; a payload beyond fig. 4.4's limit at full reach is outside for every one
(the manoeuvre holds the links at full reach for 2 s before the swing, where that static
limit says level hover is impossible)."""
import pytest

from aerial_manipulator.errors import InputError
from aerial_manipulator.sim import envelope
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.vehicle_config import load_vehicle_config


@pytest.fixture(scope='module')
def cfgs():
    return load_vehicle_config(), load_sim_config()


def test_fig44_limit_at_full_reach_is_the_pitch_moment_one(cfgs):
    """Fig. 4.4 at both links horizontal: 91.3 g (design summary, pitch moment binds)."""
    assert envelope.fig44_reach_limit_kg(cfgs[0]) == pytest.approx(0.0913, abs=5e-4)


@pytest.mark.parametrize('config', list(envelope.CONFIGS))
def test_zero_payload_slow_swing_is_inside(cfgs, config):
    """3 s swing, no payload: measured peak pitch error 7.1° baseline, 0.40° feedforward,
    0.09° with L1 (bounds: not lost, and under 15° / 1° / 0.5°, ~2× the measured)."""
    (task,) = envelope.tasks([0.0], [3.0], [config])
    row = envelope.fly(task, *cfgs)
    assert row['inside'] and not row['lost']
    bound = {'baseline': 15.0, 'feedforward': 1.0, 'feedforward + L1': 0.5}[config]
    assert row['peak_pitch_error_deg'] < bound


@pytest.mark.parametrize('config', list(envelope.CONFIGS))
def test_payload_beyond_fig44_limit_is_outside(cfgs, config):
    """1.25 × the limit (114 g): every configuration loses control (measured: all three)."""
    m = 1.25 * envelope.fig44_reach_limit_kg(cfgs[0])
    (task,) = envelope.tasks([m], [1.0], [config])
    row = envelope.fly(task, *cfgs)
    assert row['lost'] and not row['inside']


def test_tasks_are_the_grid_with_unique_ids():
    t = envelope.tasks([0.0, 0.01], [0.3, 1.0, 3.0])
    assert len(t) == 2 * 3 * 3 and len({x['id'] for x in t}) == len(t)
    assert {x['config'] for x in t} == set(envelope.CONFIGS)
    with pytest.raises(InputError, match='unknown configuration'):
        envelope.tasks([0.0], [1.0], ['pid'])


def test_a_compiled_task_flies_the_same_row_as_the_c_law(cfgs):
    """``firmware_impl`` 'compiled' is the 'c' flight with the vehicle loop compiled: the
    same row to 1e-9 (test_sim_compiled's bound and reason); the python default adds no field."""
    (plain,) = envelope.tasks([0.0], [0.3], ['baseline'])
    assert 'firmware_impl' not in plain
    rows = [envelope.fly(envelope.tasks([0.0], [0.3], ['baseline'], firmware_impl=impl)[0],
                         *cfgs) for impl in ('c', 'compiled')]
    assert rows[1]['firmware_impl'] == 'compiled' and not rows[1]['lost']
    for key in ('peak_pitch_error_deg', 'rms_pitch_error_deg', 'peak_position_error_m'):
        assert rows[1][key] == pytest.approx(rows[0][key], rel=1e-9, abs=1e-9), key
    with pytest.raises(InputError, match='firmware_impl'):
        envelope.tasks([0.0], [1.0], firmware_impl='rust')
