"""Build ``cf2.bin`` from the pinned Crazyflie firmware tree and measure its memory use.

* :func:`firmware_tree` — ``$CRAZYFLIE_BASE`` if set, else the pinned archive
  (``../shared/third_party/crazyflie-firmware-2a18fc29.tar.gz`` beside the repository, or
  ``$AERIAL_MANIPULATOR_FIRMWARE_TARBALL``) extracted once into the cache
  (:func:`~aerial_manipulator.firmware_app.native.cache_dir`); :class:`Unavailable` naming
  ``CRAZYFLIE_BASE`` when neither exists.
* :func:`ensure_toolchain` — ``arm-none-eabi-gcc`` on PATH, or installed with apt
  (``gcc-arm-none-eabi libnewlib-arm-none-eabi``, as root; apt caches the packages).
* :func:`build` — runs ``make CRAZYFLIE_BASE=…`` in a copy of ``firmware/`` (sources only,
  as a clean clone has them: :func:`copy_app`, or :func:`work_app`, the same copy at one
  fixed path in the cache that keeps the tree's objects); returns the binary, the map and
  the log.
* :func:`memory_use` — from the link map: bytes in flash (0x08…), RAM (0x20…) and CCM
  (0x10…) in all and of the app's own objects (``firmware/built-in.o``).
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tarfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from aerial_manipulator.firmware_app.native import FIRMWARE_DIR, cache_dir

PINNED = 'crazyflie-firmware-2a18fc29'
REPO = FIRMWARE_DIR.parent
#: Regions of the STM32F405 (the firmware's MEM_SIZE_*_K: flash 1008 KiB for the app).
REGIONS = {'flash': (0x08000000, 1008 * 1024), 'ram': (0x20000000, 128 * 1024),
           'ccm': (0x10000000, 64 * 1024)}
APT_PACKAGES = ('gcc-arm-none-eabi', 'libnewlib-arm-none-eabi')


class Unavailable(RuntimeError):
    """What the build needs is not on this machine (the message says what and how)."""


def tarball() -> Path:
    env = os.environ.get('AERIAL_MANIPULATOR_FIRMWARE_TARBALL')
    if env:
        return Path(env)
    for root in (REPO.parent / 'shared', Path('/work/shared')):
        path = root / 'third_party' / f'{PINNED}.tar.gz'
        if path.exists():
            return path
    return REPO.parent / 'shared' / 'third_party' / f'{PINNED}.tar.gz'


def firmware_tree() -> Path:
    """A Crazyflie firmware tree to build against (see the module doc)."""
    env = os.environ.get('CRAZYFLIE_BASE')
    if env:
        return Path(env)
    target = cache_dir() / PINNED / 'crazyflie-firmware'
    if (target / 'Makefile').exists():
        return target
    archive = tarball()
    if not archive.exists():
        raise Unavailable(f'no Crazyflie firmware tree: set CRAZYFLIE_BASE to one, or provide '
                          f'{archive} (the pinned {PINNED} snapshot)')
    tmp = cache_dir() / f'{PINNED}.extracting.{os.getpid()}'
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    with tarfile.open(archive) as tar:
        tar.extractall(tmp, filter='tar')
    try:
        os.replace(tmp, target.parent)
    except OSError:                      # another process extracted it first
        shutil.rmtree(tmp, ignore_errors=True)
    return target


def ensure_toolchain() -> str:
    """The ARM gcc's path, installing the Debian packages if missing (root only)."""
    gcc = shutil.which('arm-none-eabi-gcc')
    if gcc:
        return gcc
    if os.geteuid() != 0 or shutil.which('apt-get') is None:
        raise Unavailable('arm-none-eabi-gcc is missing and cannot be installed here '
                          f'(needs root and apt-get): apt-get install {" ".join(APT_PACKAGES)}')
    env = dict(os.environ, DEBIAN_FRONTEND='noninteractive')
    lock = ['-o', 'DPkg::Lock::Timeout=600']
    for cmd in (['apt-get', *lock, 'update', '-q'],
                ['apt-get', *lock, 'install', '-y', '-q', *APT_PACKAGES]):
        done = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if done.returncode != 0:
            raise Unavailable(f'{" ".join(cmd)} failed:\n{done.stderr[-2000:]}')
    gcc = shutil.which('arm-none-eabi-gcc')
    if not gcc:
        raise Unavailable(f'apt installed {APT_PACKAGES} but arm-none-eabi-gcc is not on PATH')
    return gcc


@dataclass
class BuildResult:
    binary: Path
    map_file: Path
    log: str


def copy_app(dest: Path) -> Path:
    """``firmware/`` as a clean clone has it (no build products) under ``dest``."""
    out = dest / 'firmware'
    shutil.copytree(FIRMWARE_DIR, out, ignore=shutil.ignore_patterns(
        'build', '*.o', '.*.cmd', '__pycache__'), dirs_exist_ok=True)
    return out


#: What :func:`work_app` deletes from the kept ``build/``: the app's generated header and
#: the linked images, so each build regenerates and relinks them.
_APP_PRODUCTS = ('generated', 'cf2.bin', 'cf2.elf', 'cf2.hex', 'cf2.map', 'cf2.dfu',
                 'firmware.elf')


@contextlib.contextmanager
def work_app(base: Path) -> Iterator[Path]:
    """A fresh :func:`copy_app` of ``firmware/`` at one fixed path in the cache (one per
    firmware tree ``base``), held under a lock while the context lasts; its ``build/`` keeps
    the tree's own objects from the previous build there.

    Why a fixed path: the firmware's Kbuild puts the app's objects beside the app's sources
    and the tree's ~590 objects under ``build/``, and records each compile's command line,
    which names the app's folder. In a new folder every time, each build compiled the whole
    firmware (~40 s on a quiet 2-core host, minutes loaded). Here the old copy (sources and
    the app's objects) is deleted and the app copied afresh, so the app is compiled from
    a clean clone's files, with its ``-Werror``, and linked anew (:data:`_APP_PRODUCTS`
    deleted); the tree's objects are rebuilt where Kbuild's own check (command line,
    ``.config``, dependencies) says so, i.e. not while the pinned tree is unchanged."""
    key = hashlib.sha256(str(Path(base).resolve()).encode()).hexdigest()[:12]
    root = cache_dir() / f'cf2-app-{key}'
    root.mkdir(parents=True, exist_ok=True)
    with open(root / '.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)    # one suite builds here at a time; others wait
        app = root / 'firmware'
        if app.exists():
            for p in app.iterdir():
                if p.name != 'build':
                    shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
            for name in _APP_PRODUCTS:
                p = app / 'build' / name
                shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
        yield copy_app(root)


def build(app_dir: Path, *, base: Path, vehicle_yaml: Path | None = None,
          jobs: int = 2) -> BuildResult:
    """``make -C app_dir CRAZYFLIE_BASE=base`` (config from ``vehicle_yaml``)."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    cmd = ['make', '-C', str(app_dir), f'CRAZYFLIE_BASE={base}', f'PYTHON={sys.executable}',
           f'-j{jobs}']
    cmd.append(f'VEHICLE_YAML={vehicle_yaml or REPO / "config" / "vehicle.yaml"}')
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    log = done.stdout + done.stderr
    if done.returncode != 0:
        raise RuntimeError(f'{" ".join(cmd)} failed:\n{log[-4000:]}')
    return BuildResult(app_dir / 'build' / 'cf2.bin', app_dir / 'build' / 'cf2.map', log)


_LINE = re.compile(r'^ (\.\S+)\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S+)$', re.M)
_OUTPUT = re.compile(r'^(\.\S+)\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)', re.M)
_LOAD = re.compile(r'^(\.\S+)\s+0x([0-9a-f]+)\s+0x([0-9a-f]+) load address 0x([0-9a-f]+)', re.M)


def _region(addr: int) -> str | None:
    for name, (start, size) in REGIONS.items():
        if start <= addr < start + size:
            return name
    return None


def memory_use(map_text: str, app_object: str = 'firmware/built-in.o') -> dict:
    """``{'total': {region: bytes}, 'app': {region: bytes}}`` from a GNU ld map; initialised
    data counts in RAM and (its load image) in flash."""
    total = dict.fromkeys(REGIONS, 0)
    app = dict.fromkeys(REGIONS, 0)
    loads = {m.group(1): int(m.group(4), 16) for m in _LOAD.finditer(map_text)}
    for m in _OUTPUT.finditer(map_text):
        name, addr, size = m.group(1), int(m.group(2), 16), int(m.group(3), 16)
        region = _region(addr)
        if region is None or size == 0:
            continue
        total[region] += size
        if (name in loads and _region(loads[name]) == 'flash' and region != 'flash'
                and 'bss' not in name):
            total['flash'] += size
    for m in _LINE.finditer(map_text):
        name, addr, size, obj = m.group(1), int(m.group(2), 16), int(m.group(3), 16), m.group(4)
        region = _region(addr)
        if region is None or not obj.endswith(app_object):
            continue
        app[region] += size
        if region != 'flash' and not name.startswith(('.bss', '.ccmbss')):
            app['flash'] += size                   # initialised data: its image in flash
    return {'total': total, 'app': app}
