"""Build the vehicle app's law (``firmware/src/law``) as a host shared library.

The same C files that go into ``cf2.bin`` (the list is ``AM_LAW_SOURCES`` of
``firmware/sources.mk``) compiled with the host's ``gcc`` (``$CC`` if set) into
``libamlaw-<key>.so``, where the key hashes the sources, the generated header and the
compiler command: a changed gain in the YAML or a changed line of C gives a new library,
an unchanged tree reuses the cached one. Cache: ``$AERIAL_MANIPULATOR_CACHE`` or
``~/.cache/aerial_manipulator``, sub-directory ``native``. Built into a temporary name and
renamed, so concurrent test processes never load a half-written file.
"""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from aerial_manipulator.errors import ConfigError
from aerial_manipulator.firmware_app.config_header import render_header
from aerial_manipulator.vehicle_config import config_dir, load_vehicle_config

#: firmware/ of the source tree, or share/aerial_manipulator/firmware when installed.
FIRMWARE_DIR = config_dir().parent / 'firmware'
HOST_SOURCES = ('host/am_host_abi.c',)
CFLAGS = ('-std=c11', '-O2', '-shared', '-fPIC', '-Wall', '-Wextra', '-Werror',
          '-ffp-contract=off')


def cache_dir() -> Path:
    """The machine's cache for built artefacts (native libraries, toolchain, firmware tree)."""
    root = os.environ.get('AERIAL_MANIPULATOR_CACHE')
    return Path(root) if root else Path.home() / '.cache' / 'aerial_manipulator'


def source_list(name: str, firmware_dir: Path = FIRMWARE_DIR) -> list[str]:
    """The files of variable ``name`` in ``firmware/sources.mk`` (paths under firmware/)."""
    text = (firmware_dir / 'sources.mk').read_text()
    m = re.search(rf'^{name}\s*:=\s*(.*)$', text, re.M)
    if m is None:
        raise ConfigError(f'{firmware_dir / "sources.mk"} has no {name}')
    return m.group(1).split()


def compiler() -> str:
    """The host C compiler: ``$CC`` or ``gcc``; ConfigError naming it when absent."""
    cc = os.environ.get('CC', 'gcc')
    if shutil.which(cc) is None:
        raise ConfigError(f'no host C compiler {cc!r} on PATH (set CC, or install gcc)')
    return cc


def build_library(vehicle=None, *, out_dir: str | os.PathLike | None = None,
                  name: str = 'amlaw', extra_sources=(), extra_flags=(),
                  extra_inputs=()) -> Path:
    """Compile the law with the header of ``vehicle`` — a loaded
    :class:`~aerial_manipulator.vehicle_config.VehicleConfig` (overrides included), a YAML
    path, or None for config/vehicle.yaml; returns the shared library's path (cached by
    content). A library that links the law into more host code (the compiled simulator loop)
    names itself ``name`` and adds ``extra_sources`` (paths under firmware/), compiler/linker
    ``extra_flags`` and ``extra_inputs`` (files its build depends on, hashed into the key)."""
    cfg = vehicle if hasattr(vehicle, 'baseline_pi') else load_vehicle_config(vehicle)
    header = render_header(cfg)
    sources = [FIRMWARE_DIR / s for s in source_list('AM_LAW_SOURCES')]
    sources += [FIRMWARE_DIR / s for s in (*HOST_SOURCES, *extra_sources)]
    includes = [FIRMWARE_DIR / d for d in source_list('AM_INCLUDE_DIRS')]
    cc = compiler()
    digest = hashlib.sha256(header.encode())
    digest.update(' '.join((cc,) + CFLAGS + tuple(extra_flags)).encode())
    inputs = sorted(p for d in includes for p in d.glob('*.h')) + [Path(p) for p in extra_inputs]
    for path in sorted(sources) + inputs:
        digest.update(path.name.encode() + path.read_bytes())
    key = digest.hexdigest()[:16]
    out = Path(out_dir) if out_dir is not None else cache_dir() / 'native'
    lib = out / f'lib{name}-{key}.so'
    if lib.exists():
        return lib
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out) as tmp:
        (Path(tmp) / 'am_vehicle_config.h').write_text(header)
        target = Path(tmp) / lib.name
        cmd = [cc, *CFLAGS, *(f'-I{d}' for d in includes), f'-I{tmp}',
               *map(str, sources), *extra_flags, '-lm', '-o', str(target)]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise ConfigError(f'host build of the firmware law failed ({" ".join(cmd)}):\n'
                              f'{done.stderr}')
        os.replace(target, lib)
    return lib
