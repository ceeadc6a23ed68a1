"""Batch flights: the same seeds give the same table serially, across processes and on a
Dask local cluster; a batch killed half-way resumes without repeating or losing a flight;
bad input is named. Tiny grids of the envelope study (each flight ~8 simulated s)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aerial_manipulator.errors import InputError
from aerial_manipulator.sim import batch, envelope

ROOT = Path(__file__).resolve().parents[1]
#: Two payloads × one swing × two configurations: four flights, distinct outcomes.
TASKS = envelope.tasks([0.0, 0.025], [1.0], ['baseline', 'feedforward'])
_SERIAL: dict = {}


def _serial_table(tmp_path_factory) -> list[dict]:
    if 'rows' not in _SERIAL:
        path = tmp_path_factory.mktemp('serial') / 'flights.csv'
        stats = batch.run_batch(TASKS, path, engine='serial', progress=False)
        assert stats['flown'] == len(TASKS) and stats['skipped'] == 0
        _SERIAL['rows'] = batch.read_table(path)
    return _SERIAL['rows']


def test_table_rows_are_the_flights(tmp_path_factory):
    rows = _serial_table(tmp_path_factory)
    assert [r['id'] for r in rows] == sorted(t['id'] for t in TASKS)
    for r, t in zip(rows, sorted(TASKS, key=lambda t: t['id'])):
        assert {k: r[k] for k in t} == t
        assert r['inside'] == (not r['lost'])
    # the zero-payload 1 s baseline is the thesis' 5.2 swing: ~16° peak pitch error
    assert 10.0 < rows[0]['peak_pitch_error_deg'] < 25.0


def test_processes_give_the_serial_table(tmp_path_factory, tmp_path):
    path = tmp_path / 'flights.csv'
    batch.run_batch(TASKS, path, engine='processes', workers=2, progress=False)
    assert batch.read_table(path) == _serial_table(tmp_path_factory)


def test_dask_local_cluster_gives_the_serial_table(tmp_path_factory, tmp_path):
    pytest.importorskip('dask.distributed', reason='dask is pinned in requirements/run.txt')
    path = tmp_path / 'flights.csv'
    tasks = TASKS[:2]
    batch.run_batch(tasks, path, engine='dask', workers=2, progress=False)
    assert batch.read_table(path) == _serial_table(tmp_path_factory)[:2]


def test_killed_batch_resumes_without_repeat_or_loss(tmp_path_factory, tmp_path):
    """The tool is SIGKILLed (with its workers) once the first flight is in the journal,
    a torn line is appended as a kill mid-write would leave, and the same command resumes."""
    out = tmp_path / 'env'
    cmd = [sys.executable, '-m', 'aerial_manipulator.tools.batch_flights', 'envelope',
           '--out', str(out), '--payloads-g', '0,25', '--swings-s', '1',
           '--configs', 'baseline,feedforward', '--workers', '1', '--quiet']
    journal = out / 'flights.csv'
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300.0
        while time.monotonic() < deadline and len(batch.read_journal(journal)) < 1:
            assert proc.poll() is None, 'the batch ended before it could be killed'
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    first = batch.read_journal(journal)
    assert 1 <= len(first) < len(TASKS)
    with open(journal, 'a', encoding='utf-8') as f:
        f.write('e01-00-1,envelope,0.02')           # torn: no newline
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f'{len(TASKS) - len(first)} flown, {len(first)} already in the journal' in done.stdout
    rows = batch.read_journal(journal)
    assert sorted(r['id'] for r in rows) == sorted(t['id'] for t in TASKS)   # each once
    assert batch.read_table(journal) == _serial_table(tmp_path_factory)
    assert (out / 'envelope.png').stat().st_size > 10_000


def test_bad_input_is_named(tmp_path):
    with pytest.raises(InputError, match='unique'):
        batch.run_batch(TASKS + TASKS[:1], tmp_path / 'a.csv', engine='serial')
    with pytest.raises(InputError, match='engine'):
        batch.run_batch(TASKS, tmp_path / 'a.csv', engine='threads')
    with pytest.raises(InputError, match='unknown study'):
        batch.fly({'id': 'x', 'study': 'nope'})
    path = tmp_path / 'b.csv'
    batch.Journal(path, None).append(dict(TASKS[0], peak_pitch_error_deg=1.0))
    other = [dict(TASKS[0], payload_kg=0.5)]
    with pytest.raises(InputError, match='payload_kg'):
        batch.run_batch(other, path, engine='serial')
