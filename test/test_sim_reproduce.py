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
