"""The main job as a user runs it: ``python3 run.py flight`` (README's first command), a real
run — three lockstep flights of the five-process graph, each recorded to a bag — checked by
what it writes."""
from __future__ import annotations

import re
import subprocess
import sys

from aerial_manipulator.harness.graph_run import CONFIGURATIONS
from conftest import REPO, child_env
from test_docs import main_job_table


def _rows(table_md: str, heading: str) -> dict[str, list[float]]:
    """The numeric columns of each row of the Markdown table under ``heading``."""
    section = heading + table_md.split(heading, 1)[1].split('\n## ', 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) == 6 and re.fullmatch(r'[-\d.]+', cells[1]):
            rows[cells[0]] = [float(c) for c in cells[1:]]
    return rows


def test_flight_runs_and_l1_takes_out_the_payload(ros_domain, tmp_path):
    """``run.py flight`` exits 0 and writes the table, the figure and one bag per
    configuration; docs/results.md (and so the README) quotes its ROS table. Bounds, from that table (RMS pitch error 33.8° baseline, 26.9° +
    feedforward, 5.3° + feedforward + L1, lockstep: the same every run): the three rows in
    that order of RMS pitch error, L1 at least 3× below feedforward alone, and each ROS row
    within 10 % of the headless reference's RMS pitch error (lockstep makes them equal to
    0.2 %; a graph that dropped or delayed an answer misses by more)."""
    out = tmp_path / 'flight'
    proc = subprocess.run([sys.executable, 'run.py', 'flight', '--out', str(out),
                           '--domain-id', str(ros_domain)], cwd=REPO, env=child_env(),
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    text = (out / 'table.md').read_text()
    ros = _rows(text, '## Flight test over ROS 2')
    ref = _rows(text, '## Headless reference')
    names = list(ros)
    assert [n.replace(' (lost control)', '') for n in names] == \
        [c.name for c in CONFIGURATIONS], text
    rms = [ros[n][1] for n in names]
    assert rms[0] > rms[1] > rms[2], rms
    assert rms[2] * 3.0 < rms[1], rms
    for n, r in zip(names, ref):
        assert abs(ros[n][1] - ref[r][1]) <= 0.10 * ref[r][1], (n, ros[n], ref[r])
    assert (out / 'flight.png').stat().st_size > 10_000
    bags = sorted(p.parent.name for p in out.glob('*/bag/metadata.yaml'))
    assert len(bags) == 3, bags
    # the quoted table: same rows, each number within 1 % (two runs on a quiet host agree to
    # the last digit; under load 18 on 2 cores one row moved by 0.03 %)
    quoted = _rows(main_job_table((REPO / 'docs' / 'results.md').read_text()), '| scenario')
    assert list(quoted) == names, (list(quoted), names)
    for n in names:
        for got, want in zip(ros[n], quoted[n]):
            assert abs(got - want) <= 0.01 * abs(want), ('docs/results.md', n, ros[n], quoted[n])
