"""Batch flights: N scenario variants flown across cores, deterministic, resumable.

A *task* is a plain dict with a unique ``id``, a ``study`` naming the function that flies it
(:data:`STUDIES`) and that study's parameters (``seed`` among them); a flight returns the
task's fields plus its metrics, one row. Rows go to a CSV *journal* the moment each flight
ends (written whole, flushed and fsynced), so a batch killed at any point loses at most the
flights still in the air: on restart the ids already in the journal are skipped, a torn last
line (the kill came mid-write) is cut off, and nothing is flown twice. The table is the
journal sorted by id (:func:`read_table`); its values depend only on the tasks, so the same
seeds give the same table serially, across processes or on a Dask cluster.

Engines (same tasks, same rows):

* ``serial``: in this process;
* ``processes``: a ``concurrent.futures.ProcessPoolExecutor`` of ``workers`` processes
  (``spawn``: each worker imports its own MuJoCo);
* ``dask``: ``dask.distributed`` — ``address`` of a running scheduler
  (``tcp://host:8786``), or a ``LocalCluster`` of ``workers`` single-threaded processes.

``mujoco.rollout`` does not fit these flights: it steps the model open-loop from given
controls, and here the firmware (Python, 500 Hz) closes the loop between steps.
"""
from __future__ import annotations

import csv
import io
import math
import os
import resource
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

from aerial_manipulator.errors import InputError

ENGINES = ('serial', 'processes', 'dask')
_CONFIGS: dict = {}


def committed_configs():
    """The committed vehicle and sim configs (config/), loaded once per process."""
    if not _CONFIGS:
        from aerial_manipulator.sim.config import load_sim_config
        from aerial_manipulator.vehicle_config import load_vehicle_config
        _CONFIGS['v'], _CONFIGS['s'] = load_vehicle_config(), load_sim_config()
    return _CONFIGS['v'], _CONFIGS['s']


def _fly_envelope(task: dict) -> dict:
    from aerial_manipulator.sim import envelope
    return envelope.fly(task, *committed_configs())


#: study name -> function flying one task of it (module-level: picklable by reference).
STUDIES = {'envelope': _fly_envelope}


def fly(task: dict) -> dict:
    """Fly one task with its study's function; returns its row."""
    try:
        fn = STUDIES[task['study']]
    except KeyError as exc:
        raise InputError(f"task {task.get('id')!r}: unknown study {task.get('study')!r} "
                         f'(one of {sorted(STUDIES)})') from exc
    return fn(task)


# --------------------------------------------------------------------------- journal
def _cell(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v)      # round-trips exactly
    return str(v)


def _parse(v: str):
    if v in ('true', 'false'):
        return v == 'true'
    for kind in (int, float):
        try:
            return kind(v)
        except ValueError:
            pass
    return v


def read_journal(path: Path) -> list[dict]:
    """The complete rows of a journal (a torn last line is cut off the file)."""
    path = Path(path)
    if not path.exists():
        return []
    raw = path.read_bytes()
    keep = raw[:raw.rfind(b'\n') + 1]
    if len(keep) != len(raw):
        with open(path, 'r+b') as f:
            f.truncate(len(keep))
    rows = list(csv.DictReader(io.StringIO(keep.decode('utf-8'))))
    return [{k: v if k == 'id' else _parse(v) for k, v in r.items()} for r in rows]


def read_table(path: Path) -> list[dict]:
    """The journal's rows sorted by id: the batch's result table."""
    return sorted(read_journal(path), key=lambda r: r['id'])


def write_table(rows: list[dict], path: Path) -> None:
    """``rows`` (all with the same columns) as a CSV file, values as the journal writes them."""
    path = Path(path)
    tmp = path.with_name(path.name + '.tmp')
    tmp.unlink(missing_ok=True)
    j = Journal(tmp, None)
    for r in rows:
        j.append(r)
    if not rows:
        tmp.write_text('')
    os.replace(tmp, path)


class Journal:
    """Append-only CSV of finished flights; the header is that of the first row written."""

    def __init__(self, path: Path, columns: list[str] | None) -> None:
        self.path, self.columns = Path(path), columns

    def append(self, row: dict) -> None:
        """Write one row in one call, then flush and fsync: a kill leaves at most a torn last
        line, which :func:`read_journal` cuts off."""
        new = self.columns is None
        if new:
            self.columns = list(row)
        if list(row) != self.columns:
            raise InputError(f"row {row.get('id')!r} has columns {list(row)}, the journal "
                             f'{self.path} has {self.columns}')
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator='\n')
        if new:
            w.writerow(self.columns)
        w.writerow([_cell(row[c]) for c in self.columns])
        with open(self.path, 'a', encoding='utf-8') as f:
            f.write(buf.getvalue())
            f.flush()
            os.fsync(f.fileno())


# --------------------------------------------------------------------------- running
class Progress:
    """A one-line progress bar on ``stream``: done/total, flights/s of this run, ETA."""

    def __init__(self, total: int, done: int, stream=sys.stderr, enabled: bool = True) -> None:
        self.total, self.done, self.stream, self.enabled = total, done, stream, enabled
        self.start, self.flown = time.perf_counter(), 0

    def tick(self) -> None:
        """One more flight finished."""
        self.done += 1
        self.flown += 1
        if not self.enabled:
            return
        el = time.perf_counter() - self.start
        rate = self.flown / el if el > 0 else math.inf
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        bar = '#' * round(30 * self.done / self.total)
        self.stream.write(f'\r[{bar:30s}] {self.done}/{self.total} flights, {rate:.2f}/s, '
                          f'ETA {eta:.0f} s ')
        if self.done == self.total:
            self.stream.write('\n')
        self.stream.flush()


def _check_tasks(tasks: list[dict]) -> None:
    ids = [t.get('id') for t in tasks]
    if any(not isinstance(i, str) or not i for i in ids):
        raise InputError('every task needs a non-empty string id')
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise InputError(f'task ids must be unique; repeated: {dup[:5]}')


def _check_resumed(tasks: list[dict], done_rows: list[dict], journal: Path) -> None:
    """A journal row with a task's id must have been flown from that very task."""
    by_id = {r['id']: r for r in done_rows}
    for t in tasks:
        r = by_id.get(t['id'])
        if r is None:
            continue
        diff = [k for k, v in t.items() if r.get(k) != v]
        if diff:
            k = diff[0]
            raise InputError(f"journal {journal} holds flight {t['id']!r} with {k}="
                             f"{r.get(k)!r}, but this batch's task has {k}={t[k]!r}: "
                             'another batch wrote it (use another output directory)')


def run_batch(tasks: list[dict], journal: Path, *, engine: str = 'processes',
              workers: int | None = None, address: str | None = None,
              progress: bool = True) -> dict:
    """Fly every task not yet in ``journal``; returns counts and this run's times.

    ``{'total', 'skipped' (already in the journal), 'flown', 'wall_s', 'cpu_s'}`` (CPU: see
    :func:`_cpu_s`; None on Dask, whose workers' time this process does not see)."""
    if engine not in ENGINES:
        raise InputError(f'engine must be one of {ENGINES}, got {engine!r}')
    _check_tasks(tasks)
    journal = Path(journal)
    done_rows = read_journal(journal)
    done = {r['id'] for r in done_rows}
    _check_resumed(tasks, done_rows, journal)
    todo = [t for t in tasks if t['id'] not in done]
    j = Journal(journal, list(done_rows[0]) if done_rows else None)
    bar = Progress(len(tasks), len(tasks) - len(todo), enabled=progress)
    workers = max(1, int(workers or os.cpu_count() or 1))
    t0, c0 = time.perf_counter(), _cpu_s()
    if todo:
        runner = {'serial': _serial, 'processes': _processes, 'dask': _dask}[engine]
        for row in runner(todo, workers, address):
            j.append(row)
            bar.tick()
    return {'total': len(tasks), 'skipped': len(tasks) - len(todo), 'flown': len(todo),
            'wall_s': time.perf_counter() - t0,
            'cpu_s': None if engine == 'dask' else _cpu_s() - c0}


def _cpu_s() -> float:
    """CPU seconds of this process and its ended children (the process pool's workers once
    it has shut down)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _serial(todo, _workers, _address):
    for t in todo:
        yield fly(t)


def _processes(todo, workers, _address):
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context('spawn')) as ex:
        futures = [ex.submit(fly, t) for t in todo]
        for f in as_completed(futures):
            yield f.result()


def _dask(todo, workers, address):
    from dask.distributed import Client, LocalCluster, as_completed as dask_completed
    cluster = None if address else LocalCluster(n_workers=workers, threads_per_worker=1,
                                                processes=True, dashboard_address=None)
    try:
        with Client(address or cluster) as client:
            futures = [client.submit(fly, t, key=f'flight-{t["id"]}', pure=False) for t in todo]
            for f in dask_completed(futures):
                yield f.result()
    finally:
        if cluster is not None:
            cluster.close()
