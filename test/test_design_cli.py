"""The ``design`` console script: sub-commands write their figures and summary from a config."""
import math
import subprocess

import pytest
import yaml

from conftest import child_env, executable

from aerial_manipulator.tools import design_cli
from aerial_manipulator.vehicle_config import default_config_path


def test_console_script_all(tmp_path):
    out = tmp_path / 'design'
    proc = subprocess.run([executable('design'), 'all', '--out', str(out)],
                          capture_output=True, text=True, timeout=120, env=child_env())
    assert proc.returncode == 0, proc.stderr
    for name in ('workspace.png', 'workspace_payload_map.png', 'budget.md', 'summary.md'):
        assert (out / name).stat().st_size > 500
    summary = (out / 'summary.md').read_text()
    assert 'hanging straight down: 1388.0 g (thrust binds)' in summary
    assert 'full reach forward (horizontal): 91.3 g (pitch moment binds)' in summary
    assert '| airframe alone (no arm) | 220 | 7.51 |' in summary
    assert (out / 'workspace_payload_map.png').stat().st_size < 200_000


def test_changed_link_length_changes_answers(tmp_path, capsys):
    """A user lengthening link 2 gets a longer reach and a smaller full-reach payload."""
    data = yaml.safe_load(default_config_path().read_text())
    data['manipulator']['link2']['length_m'] = 0.15
    cfg_path = tmp_path / 'vehicle.yaml'
    cfg_path.write_text(yaml.safe_dump(data))
    assert design_cli.main(['payload-map', '--config', str(cfg_path), '--out',
                            str(tmp_path / 'o'), '--grid-mm', '4']) == 0
    text = capsys.readouterr().out
    m = data['manipulator']
    la, lb = m['link1']['length_m'], 0.15
    c = data['quadrotor']['arm_length_m'] / math.sqrt(2.0)     # A(T) = (L/√2) T, low thrust
    m0 = data['quadrotor']['mass_kg'] + m['servo_mass_kg'] + m['link1']['mass_kg'] \
        + m['link2']['mass_kg']
    own = m['link1']['mass_kg'] * m['link1']['com_distance_m'] \
        + m['link2']['mass_kg'] * (la + m['link2']['com_distance_m'])
    grams = 1e3 * (c * m0 - own) / (la + lb - c)
    assert grams == pytest.approx(69.2, abs=0.05)               # was 91.3 g with l_b = 0.10
    assert f'full reach forward (horizontal): {grams:.1f} g (pitch moment binds)' in text
    assert (tmp_path / 'o' / 'workspace_payload_map.png').exists()


def test_bad_config_is_reported(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    data = yaml.safe_load(default_config_path().read_text())
    data['servo']['torque_limit_nm'] = -1.0
    bad.write_text(yaml.safe_dump(data))
    assert design_cli.main(['budget', '--config', str(bad), '--out', str(tmp_path)]) == 2
    assert 'servo.torque_limit_nm' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        design_cli.main(['no-such-command'])
