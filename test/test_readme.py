"""The README stays true: its two quick-start commands and CI's command (the rest of the
README and docs/: test_docs.py)."""
from __future__ import annotations

import re

from conftest import REPO


def _quick_start_commands() -> list[str]:
    text = (REPO / 'README.md').read_text()
    section = text.split('## Quick start', 1)[1]
    block = re.search(r'```[^\n]*\n(.*?)```', section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def test_quick_start_is_two_commands_and_ci_runs_the_second():
    cmds = _quick_start_commands()
    assert cmds == ['python3 run.py flight', 'python3 run.py test']
    ci = [ln for ln in (REPO / '.ci' / 'run').read_text().splitlines()
          if ln.strip() and not ln.lstrip().startswith(('#', 'set ', 'cd '))]
    assert ci[-1].strip() == cmds[1]
