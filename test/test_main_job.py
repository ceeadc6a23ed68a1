"""The main job as a user runs it: ``python3 run.py flight`` (README's first command), real
runs checked by what they write — the flight programme (some of its segments: the whole
programme takes ~2 minutes here, docs/thesis_ch5.md) and the three-configuration swing test
(``--swing``)."""
from __future__ import annotations

import re
import subprocess
import sys

from aerial_manipulator.harness.graph_run import CONFIGURATIONS
from conftest import REPO, child_env
from test_docs import main_job_table, programme_table, table_rows


def _rows(table_md: str, heading: str) -> dict[str, list[float]]:
    """The numeric columns of each row of the Markdown table under ``heading``."""
    section = heading + table_md.split(heading, 1)[1].split('\n## ', 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) == 6 and re.fullmatch(r'[-\d.]+', cells[1]):
            rows[cells[0]] = [float(c) for c in cells[1:]]
    return rows


def _run_flight(args, ros_domain) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, 'run.py', 'flight', *args,
                           '--domain-id', str(ros_domain)], cwd=REPO, env=child_env(),
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def _check(text: str, segment: str, check: str) -> float:
    """The ROS run's value of ``check`` for ``segment`` in programme.md's ground table."""
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) == 4 and cells[:3] == [segment, 'ROS', check]:
            return float(cells[3])
    raise AssertionError(f'no {segment} / ROS / {check} row in programme.md:\n{text}')


def test_flight_programme_takeoff_fast_trial_and_landing(ros_domain, tmp_path):
    """``run.py flight --segments takeoff,trial6,land`` exits 0 and writes programme.md, a
    figure and a bag per segment. Bounds: take-off to hover in ≤ 5 s with ≤ 0.2 m overshoot,
    touchdown ≤ 0.5 m/s and disarmed ≤ 1 s after (the issue's); trial 6 over ROS within 10 %
    of its headless RMS pitch error (the flight table's tolerance) and of the README's
    quoted row (lockstep; a run-to-run spread of ~0.1° RMS pitch was seen under load, 8 % of
    it), its peak position error within 5 % of the quoted one."""
    out = tmp_path / 'programme'
    proc = _run_flight(['--segments', 'takeoff,trial6,land', '--out', str(out)], ros_domain)
    assert proc.stdout.count('[') >= 3, proc.stdout[-2000:]
    text = (out / 'programme.md').read_text()
    assert _check(text, 'take-off', 'time to hover ±5 cm (s)') <= 5.0, text
    assert _check(text, 'take-off', 'overshoot above 1 m (m)') <= 0.2, text
    assert _check(text, 'landing', 'touchdown speed (m/s)') <= 0.5, text
    assert _check(text, 'landing', 'disarmed after touchdown (s)') <= 1.0, text
    ros = _rows(text, '## Flight programme over ROS 2')
    ref = _rows(text, '## The same scenarios headless')
    (name,), (ref_name,) = list(ros), list(ref)
    assert name.startswith('trial6') and ref_name == name, (name, ref_name)
    assert abs(ros[name][1] - ref[name][1]) <= 0.10 * ref[name][1], (ros[name], ref[name])
    quoted = programme_table((REPO / 'README.md').read_text())['trial 6, full, 25 g, fast']
    assert abs(ros[name][1] - quoted[1]) <= 0.10 * quoted[1], ('README', ros[name], quoted)
    assert abs(ros[name][2] - quoted[2]) <= 0.05 * quoted[2], ('README', ros[name], quoted)
    for seg in ('takeoff', 'trial6', 'land'):
        assert (out / f'{seg}.png').stat().st_size > 10_000, seg
        assert (out / seg / 'bag' / 'metadata.yaml').exists(), seg


def test_flight_swing_runs_and_l1_takes_out_the_payload(ros_domain, tmp_path):
    """``run.py flight --swing`` exits 0 and writes the table, the figure and one bag per
    configuration; docs/results.md quotes its ROS table. Bounds, from that table (RMS pitch
    error 33.8° baseline, 26.9° + feedforward, 5.3° + feedforward + L1, lockstep: the same
    every run): the three rows in that order of RMS pitch error, L1 at least 3× below
    feedforward alone, and each ROS row within 10 % of the headless reference's RMS pitch
    error (lockstep makes them equal to 0.2 %; a graph that dropped or delayed an answer
    misses by more)."""
    out = tmp_path / 'flight'
    _run_flight(['--swing', '--out', str(out)], ros_domain)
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
    quoted = table_rows(main_job_table((REPO / 'docs' / 'results.md').read_text()))
    assert list(quoted) == names, (list(quoted), names)
    for n in names:
        for got, want in zip(ros[n], quoted[n]):
            assert abs(got - want) <= 0.01 * abs(want), ('docs/results.md', n, ros[n], quoted[n])
