"""The ``reproduce`` command end to end on its shortest part (fig. 5.1 + the model check)."""
import re

from aerial_manipulator.tools.reproduce import main


def test_reproduce_writes_figure_and_table(tmp_path, capsys):
    assert main(['--only', '5.1', '-o', str(tmp_path)]) == 0
    png = tmp_path / 'fig5_01.png'
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 10_000
    text = (tmp_path / 'table.md').read_text()
    err = float(re.search(r'max relative error ([0-9.e+-]+)', text).group(1))
    assert err < 1e-6
    assert '| scenario | peak pitch err (deg) |' in text
    assert str(tmp_path) in capsys.readouterr().out


def test_reproduce_envelope_part_resumes_the_committed_table(tmp_path, capsys):
    """``--only envelope`` runs batch_flights into OUT/envelope; seeded with the committed
    90-flight table as its journal it flies nothing (every id is there, from the same tasks:
    a changed grid would be refused) and draws the figure and summary from it."""
    from conftest import REPO
    journal = tmp_path / 'envelope' / 'flights.csv'
    journal.parent.mkdir()
    journal.write_bytes((REPO / 'docs' / 'figures' / 'envelope_table.csv').read_bytes())
    assert main(['--only', 'envelope', '-o', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert 'this run: 0 flown, 90 already in the journal' in out
    assert '| feedforward + L1 | 16 / 30 |' in out
    assert (tmp_path / 'envelope' / 'envelope.png').stat().st_size > 10_000
