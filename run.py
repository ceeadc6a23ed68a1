#!/usr/bin/env python3
"""Bootstrap and run: the two commands of the README.

    python3 run.py flight [ARGS ...]   # the simulated flight (the main job)
    python3 run.py test   [PYTEST ARGS ...]   # the whole test suite

Needs only python3 (3.11) with venv and pip. The first run creates ``.venv``
beside this file, installs the pinned requirements from ``requirements/`` and
the package itself (editable, so its console scripts land in ``.venv/bin``).
A stamp of the requirement and packaging files makes a re-run skip all of that
when nothing changed.
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / '.venv'
PY = VENV / 'bin' / 'python'
PACKAGING = ('setup.py', 'setup.cfg', 'package.xml')
JOBS = {
    'flight': ('run.txt', ['-m', 'aerial_manipulator.tools.main_job']),
    'test': ('test.txt', ['-m', 'pytest', '-q', '-p', 'no:cacheprovider', '--durations=30',
                          'test']),
}


def _digest(req_file: str) -> str:
    h = hashlib.sha256()
    names = ['requirements/run.txt', f'requirements/{req_file}', *PACKAGING]
    for name in sorted(set(names)):
        h.update(name.encode())
        h.update((ROOT / name).read_bytes())
    return h.hexdigest()


def _ensure_env(req_file: str) -> None:
    if sys.version_info[:2] < (3, 11):
        sys.exit(f'run.py: Python 3.11 or newer is needed, this is {sys.version.split()[0]}')
    if not PY.exists():
        print(f'run.py: creating {VENV.relative_to(ROOT)} ...', flush=True)
        venv.EnvBuilder(with_pip=True, clear=True).create(VENV)
    stamp = VENV / f'.stamp-{req_file}'
    want = _digest(req_file)
    if stamp.exists() and stamp.read_text() == want:
        return
    print(f'run.py: installing requirements/{req_file} (pinned) ...', flush=True)
    pip = [str(PY), '-m', 'pip', '--disable-pip-version-check', '-q']
    subprocess.run([*pip, 'install', '-r', str(ROOT / 'requirements' / req_file)], check=True)
    subprocess.run([*pip, 'install', '--no-deps', '--no-build-isolation', '-e', str(ROOT)],
                   check=True)
    stamp.write_text(want)
    for included in _included(req_file):   # installed with it: the test set holds run.txt
        (VENV / f'.stamp-{included}').write_text(_digest(included))


def _included(req_file: str) -> list[str]:
    """The requirement files ``req_file`` includes (``-r NAME`` lines, in requirements/)."""
    lines = (ROOT / 'requirements' / req_file).read_text().splitlines()
    return [line.split(None, 1)[1].strip() for line in lines
            if line.startswith('-r ') and (ROOT / 'requirements' /
                                           line.split(None, 1)[1].strip()).is_file()]


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in JOBS:
        print(__doc__)
        return 2
    req_file, command = JOBS[argv[0]]
    try:
        _ensure_env(req_file)
    except subprocess.CalledProcessError as exc:
        print(f'run.py: set-up failed: {exc}', file=sys.stderr)
        return 1
    return subprocess.call([str(PY), *command, *argv[1:]], cwd=ROOT, env=job_env(os.environ))


def job_env(base) -> dict:
    """The job's environment: ``base`` plus the venv's executables on PATH and, unless the
    user chose otherwise, DDS discovery kept on this host (the bench default)."""
    env = dict(base)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PATH'] = os.pathsep.join([str(VENV / 'lib' / 'aerial_manipulator'), str(VENV / 'bin'),
                                   env.get('PATH', '')])
    return env


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
