"""Build ``cf2.bin`` from the pinned Crazyflie firmware tree and measure its memory use.

* :func:`firmware_tree` — ``$CRAZYFLIE_BASE`` if set, else the pinned archive
  (``../shared/third_party/crazyflie-firmware-2a18fc29.tar.gz`` beside the repository, or
  ``$AERIAL_MANIPULATOR_FIRMWARE_TARBALL``) extracted once into the cache
  (:func:`~aerial_manipulator.firmware_app.native.cache_dir`); :class:`Unavailable` naming
  ``CRAZYFLIE_BASE`` when neither exists.
* :func:`ensure_toolchain` — ``arm-none-eabi-gcc`` on PATH, or installed with apt
  (``gcc-arm-none-eabi libnewlib-arm-none-eabi``, as root; apt caches the packages).
* :func:`build` — copies ``firmware/`` (sources only, as a clean clone has them) to a work
  directory and runs ``make CRAZYFLIE_BASE=…``; returns the binary, the map and the log.
* :func:`memory_use` — from the link map: bytes in flash (0x08…), RAM (0x20…) and CCM
  (0x10…) in all and of the app's own objects (``firmware/built-in.o``).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tarfile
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
        'build', '*.o', '.*.cmd', '__pycache__'))
    return out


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
