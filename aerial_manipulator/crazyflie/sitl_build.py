"""Build the Crazyflie firmware as a native Linux program (software in the loop), cached.

The SITL fork of the firmware (``crazyflie-firmware-sitl-<commit>.tar.gz`` among the shared
third-party archives) builds with plain CMake (``sitl_make/``, FreeRTOS' POSIX port) into one
executable, ``cf2``, a UDP client of a physics process
(:mod:`aerial_manipulator.crazyflie.sitl_hub`). :func:`sitl_binary` extracts the archive,
optionally adds an out-of-tree app's C sources (``firmware/`` of this repository), runs
``cmake`` and ``make cf2`` and returns the executable's path. The result lives in a cache
directory keyed by the SHA-256 of the archive and of the app's files, so the first call costs
the build (~15 s on two cores, up to a minute on a busy host) and every later one a hash; a
file lock lets parallel callers (tests, nodes) share one build.

Where things are found (environment variables override):

* the archive: ``AERIAL_MANIPULATOR_THIRD_PARTY`` (a folder), else ``shared/third_party``
  beside or above the package's checkout;
* the cache: ``AERIAL_MANIPULATOR_CACHE``, else ``~/.cache/aerial_manipulator``; builds go to
  ``<cache>/sitl/<key>/``.

Needs ``cmake``, ``make`` and a C compiler on ``PATH``; :func:`unavailable_reason` says which
is missing (the tests skip with it), :class:`SitlBuildError` carries the failing command and
the tail of its log.
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
import re
import tarfile
from pathlib import Path

from aerial_manipulator.errors import StartupError

ARCHIVE_GLOB = 'crazyflie-firmware-sitl-*.tar.gz'
_TREE = 'crazyflie-firmware-sitl'
_TOOLS = ('cmake', 'make', 'cc')
#: Changes this module makes to the tree (part of the cache key): :func:`_patch_link`,
#: :func:`_patch_force_mode`, :func:`_patch_step_per_imu`, :func:`_patch_tick_to_sim`.
PATCHES = ('socketlink-blocking-queue', 'force-mode-distribution', 'stabilizer-step-per-imu',
           'tick-is-simulation-clock')


class SitlBuildError(StartupError):
    """The SITL firmware could not be built: the message names the step and shows its log."""


def unavailable_reason() -> str | None:
    """Why a SITL build cannot be made here (missing tool or archive), or None."""
    missing = [t for t in _TOOLS if shutil.which(t) is None]
    if missing:
        return f'no {", ".join(missing)} on PATH (needed to build the SITL firmware)'
    try:
        find_archive()
    except SitlBuildError as exc:
        return str(exc)
    return None


def find_archive() -> Path:
    """The SITL archive (see the module docstring for where it is looked for)."""
    env = os.environ.get('AERIAL_MANIPULATOR_THIRD_PARTY')
    here = Path(__file__).resolve()
    folders = [Path(env)] if env else [p / 'shared' / 'third_party' for p in here.parents]
    for folder in folders:
        found = sorted(folder.glob(ARCHIVE_GLOB)) if folder.is_dir() else []
        if found:
            return found[-1]
    where = env or 'shared/third_party above ' + str(here.parent)
    raise SitlBuildError(f'no {ARCHIVE_GLOB} in {where} '
                         '(set AERIAL_MANIPULATOR_THIRD_PARTY to its folder)')


def cache_root() -> Path:
    """The project's build cache folder (see the module docstring)."""
    env = os.environ.get('AERIAL_MANIPULATOR_CACHE')
    return Path(env) if env else Path.home() / '.cache' / 'aerial_manipulator'


#: The app's servo output for SITL builds (sends the pulses to the physics, see the file).
SERVO_LINK_SOURCE = Path(__file__).resolve().parent / 'sitl_app' / 'am_servo_pwm_sitl_link.c'
#: Force-included into the app's files: the names the fork spells differently (see the file).
COMPAT_HEADER = SERVO_LINK_SOURCE.parent / 'am_sitl_compat.h'
#: What the app's ``app-config`` switches on, as the SITL build's -D flags.
APP_DEFINES = ('CONFIG_APP_ENABLE=1', 'CONFIG_APP_PRIORITY=1', 'CONFIG_APP_STACKSIZE=400',
               'CONFIG_CONTROLLER_OOT=1')


def app_sources(app_dir: Path) -> list[Path]:
    """The app's C files a SITL build compiles: ``AM_LAW_SOURCES`` and ``AM_APP_SOURCES`` of
    its ``sources.mk``, and :data:`SERVO_LINK_SOURCE` in place of ``AM_SITL_SOURCES``."""
    from aerial_manipulator.firmware_app.native import source_list
    app_dir = Path(app_dir)
    if not (app_dir / 'sources.mk').is_file():
        raise SitlBuildError(f'app folder {app_dir} has no sources.mk')
    names = source_list('AM_LAW_SOURCES', app_dir) + source_list('AM_APP_SOURCES', app_dir)
    return [app_dir / n for n in names] + [SERVO_LINK_SOURCE]


def _app_header(app_dir: Path, vcfg) -> tuple[str, str, list[Path]]:
    """(header file name, its text from the vehicle config, include folders) of the app."""
    from aerial_manipulator.firmware_app.config_header import render_header
    from aerial_manipulator.firmware_app.native import source_list
    name = source_list('AM_CONFIG_HEADER', Path(app_dir))[0]
    dirs = [Path(app_dir) / d for d in source_list('AM_INCLUDE_DIRS', Path(app_dir))]
    return name, render_header(vcfg), dirs


def build_key(archive: Path, app_dir: Path | None, sysid: dict | None = None,
              header: str = '') -> str:
    """SHA-256 (first 16 hex digits) of the archive, the patches, the sysid defaults, the
    app's generated header and its C files (names + bytes)."""
    h = hashlib.sha256(Path(archive).read_bytes())
    h.update(repr((PATCHES, sorted((sysid or {}).items()), header)).encode())
    if app_dir is not None:
        for f in app_sources(app_dir) + sorted(Path(app_dir).rglob('*.h')) + [COMPAT_HEADER]:
            h.update(f.name.encode() + b'\0' + f.read_bytes())
    return h.hexdigest()[:16]


def sitl_binary(app_dir: Path | None = None, *, sysid: dict | None = None, vcfg=None,
                cache: Path | None = None, jobs: int = 2) -> Path:
    """Path of the built ``cf2`` SITL executable (building it first when not cached).

    ``app_dir``: the out-of-tree app (``firmware/``: :func:`app_sources`, its header rendered
    from ``vcfg``, the vehicle config, compiled in with :data:`APP_DEFINES`); None = the
    stock firmware.
    ``sysid``: start values of the ``quadSysId`` parameters (``armLength`` m,
    ``thrustToTorque`` m, ``pwmToThrustA``/``B`` N: see
    :func:`~aerial_manipulator.crazyflie.sitl_protocol.vehicle_sysid`), written into the
    power distribution's initialisers; None keeps the fork's (a cf2's).
    """
    archive = find_archive()
    app = Path(app_dir).resolve() if app_dir is not None else None
    root = Path(cache) if cache is not None else cache_root()
    header = None
    if app is not None:
        if vcfg is None:
            raise SitlBuildError('an app build needs the vehicle config (vcfg) for its header')
        header = _app_header(app, vcfg)
    out = root / 'sitl' / build_key(archive, app, sysid, header[1] if header else '')
    binary = out / 'build' / 'cf2'
    if binary.is_file():
        return binary
    out.mkdir(parents=True, exist_ok=True)
    with open(out / '.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)           # one builder; the others wait, then reuse
        if not binary.is_file():
            _build(archive, app, header, sysid, out, jobs)
    return binary


def _build(archive: Path, app: Path | None, header, sysid: dict | None, out: Path,
           jobs: int) -> None:
    tree = out / _TREE
    if tree.exists():
        shutil.rmtree(tree)                         # a half-extracted earlier attempt
    with tarfile.open(archive) as tar:
        tar.extractall(out, filter='tar')
    if not (tree / 'sitl_make' / 'CMakeLists.txt').is_file():
        raise SitlBuildError(f'{archive} has no {_TREE}/sitl_make/CMakeLists.txt')
    _patch_link(tree / 'src' / 'hal' / 'src' / 'socketlink.c')
    _patch_force_mode(tree / 'src' / 'modules' / 'src' / 'power_distribution_sitl.c')
    _patch_step_per_imu(tree / 'src' / 'hal' / 'src' / 'sensors_sitl.c')
    _patch_tick_to_sim(tree / 'vendor' / 'FreeRTOS' / 'portable' / 'ThirdParty' / 'GCC'
                       / 'Posix' / 'port.c')
    if sysid:
        _set_sysid(tree / 'src' / 'modules' / 'src' / 'power_distribution_sitl.c', sysid)
    if app is not None:
        _add_app(tree, app, header, out / 'generated')
    # version.c is generated by the tree's template with "python"; made here with this
    # interpreter so the build needs no "python" on PATH (the custom command then sees it)
    _run([sys.executable, 'tools/make/versionTemplate.py', 'src/utils/src/version.vtpl',
          'version.c'], tree, out / 'version.log')
    build = out / 'build'
    build.mkdir(exist_ok=True)
    _run(['cmake', '-DCMAKE_BUILD_TYPE=Release', str(tree / 'sitl_make')], build,
         out / 'cmake.log')
    _run(['make', f'-j{int(jobs)}', 'cf2'], build, out / 'make.log')
    if not (build / 'cf2').is_file():
        raise SitlBuildError(f'make finished without {build / "cf2"}')


def _patch_link(source: Path) -> None:
    """Make the socket link lose nothing: its receive task hands each datagram to a 5-deep
    queue without waiting, so on a busy host a burst of 1 kHz sensor packets fills it and a
    ground request is dropped (cflib, which relies on the radio's acknowledged link, then
    waits forever for the answer). The cf2's radio link retransmits until acknowledged; here
    the task waits for room instead, the datagrams wait in the socket's buffer, in order."""
    text = source.read_text()
    old = 'xQueueSend(crtpPacketDelivery, &p, 0);'
    if text.count(old) != 1:
        raise SitlBuildError(f'{source.name}: expected one "{old}" to patch')
    source.write_text(text.replace(old, 'xQueueSend(crtpPacketDelivery, &p, portMAX_DELAY);'))


def _patch_force_mode(source: Path) -> None:
    """Give the fork's empty ``controlModeForce`` distribution a body (the app's controller
    uses it): each normalised force n ∈ [0, 1] is a fraction of the motor's full-duty force
    ``A + B``, turned into a duty by the same inversion of ``f = A p² + B p`` the fork uses
    for force/torque (cf2 upstream sends ``n · 65535`` to motors whose counts are force)."""
    text = source.read_text()
    old = '  // Not implemented yet\n}'
    if text.count(old) != 1:
        raise SitlBuildError(f'{source.name}: expected one empty powerDistributionForce')
    source.write_text(text.replace(old, _FORCE_BODY))


_FORCE_BODY = '''  for (int i = 0; i < STABILIZER_NR_OF_MOTORS; i++) {
    float n = control->normalizedForces[i];
    n = n < 0.0f ? 0.0f : (n > 1.0f ? 1.0f : n);
    const float f = n * (pwmToThrustA + pwmToThrustB);
    const float pwm = (-pwmToThrustB + sqrtf(pwmToThrustB * pwmToThrustB
                       + 4.0f * pwmToThrustA * f)) / (2.0f * pwmToThrustA);
    motorThrustUncapped->list[i] = pwm * UINT16_MAX;
  }
}'''


def _replace_once(source: Path, old: str, new: str, what: str) -> None:
    text = source.read_text()
    if text.count(old) != 1:
        raise SitlBuildError(f'{source.name}: expected one {what} to patch')
    source.write_text(text.replace(old, new))


def _patch_step_per_imu(source: Path) -> None:
    """One stabilizer step per IMU sample. The fork's sensor task releases a step
    (``dataReady``) after *every* packet of the simulation port, the barometer's too: at the
    hub's 1 kHz IMU and 100 Hz barometer the stabilizer ran 1100 steps per simulated second,
    so the app's law, whose dt is fixed (2 ms a 500 Hz cycle), integrated 10 % faster than
    the physics and its position loop ran at 110 Hz. On a cf2 the step is the IMU's
    data-ready interrupt; here the IMU packet alone gives it."""
    _replace_once(source, '    xSemaphoreGive(dataReady);\n', '',
                  'step release after every packet')
    _replace_once(source, '        xQueueOverwrite(gyroDataQueue, &sensors.gyro);\n',
                  '        xQueueOverwrite(gyroDataQueue, &sensors.gyro);\n'
                  '        xSemaphoreGive(dataReady);\n', 'gyro queue write')


#: The environment variable naming the file whose first 4 bytes (uint32, little-endian) the
#: hub keeps at its step count: the vehicle's clock in ms (:func:`_patch_tick_to_sim`).
SIM_CLOCK_ENV = 'AM_SITL_CLOCK_FILE'


def _patch_tick_to_sim(source: Path) -> None:
    """The FreeRTOS tick is the simulation's clock (one tick per physics step, 1 ms).

    FreeRTOS' POSIX port ticks once per SIGALRM of a 1 ms wall-clock timer, and signals that
    arrive while the process is not scheduled merge: on a busy host the firmware lost 10–30 %
    of its ticks, while the hub, which drops the lag of its own stalls, ran the physics at
    83–94 % of the wall clock. The stabilizer steps per IMU sample (simulation time) but the
    log timestamps, the supervisor's and commander's timeouts and every task period count
    ticks, so the ground side, which times the vehicle by the log timestamps, saw rates and
    integrals change up to 1.25 × too fast per second of stamp (the L1 predictor's Δ, the
    angular-acceleration estimate's differences). On a cf2 the tick and the IMU share one
    crystal. Patched: with :data:`SIM_CLOCK_ENV` set, the port maps that file; until the
    hub's count is non-zero the tick runs on the timer as before (start-up, handshake), from
    then on every SIGALRM brings the tick count to ``base + count`` — several ticks after a
    burst, none while the hub stalls — so 1 tick = 1 physics step = 1 ms of the hub's
    simulation clock, whatever the host's load. The count is read from memory, not from the
    sensor packets: a tick that waited for the link task to read a packet would deadlock the
    link, which sleeps a tick between its polls."""
    _replace_once(source, '#include <time.h>\n',
                  '#include <time.h>\n#include <fcntl.h>\n#include <sys/mman.h>\n'
                  '#include <unistd.h>\n', '"#include <time.h>"')
    _replace_once(source, 'static uint64_t prvTickCount;\n',
                  'static uint64_t prvTickCount;\n'
                  'static volatile uint32_t *pxSimSteps = NULL;   /* the hub\'s step count */\n',
                  'prvTickCount')
    _replace_once(source, '\tprvStartTimeNs = prvGetTimeNs();\n}\n', _CLOCK_MAP,
                  'end of prvSetupTimerInterrupt')
    _replace_once(source, '\t\txTaskIncrementTick();\n', _TICK_BODY, 'xTaskIncrementTick()')


_CLOCK_MAP = f'''\tprvStartTimeNs = prvGetTimeNs();
\t{{
\t\tconst char *pcClock = getenv( "{SIM_CLOCK_ENV}" );
\t\tif( pcClock != NULL )
\t\t{{
\t\t\tconst int iFd = open( pcClock, O_RDONLY );
\t\t\tvoid *pvMap = iFd < 0 ? MAP_FAILED : mmap( NULL, 4096, PROT_READ, MAP_SHARED, iFd, 0 );
\t\t\tif( pvMap == MAP_FAILED )
\t\t\t{{
\t\t\t\tprvFatalError( "mmap of the simulation clock", errno );
\t\t\t}}
\t\t\tpxSimSteps = ( volatile uint32_t * )pvMap;
\t\t\tclose( iFd );
\t\t}}
\t}}
}}
'''

_TICK_BODY = '''\t\t{
\t\t\tstatic int64_t xSimBase = 0;
\t\t\tstatic int xLocked = 0;
\t\t\tconst int64_t xSteps = pxSimSteps == NULL ? 0
\t\t\t\t: ( int64_t )__atomic_load_n( pxSimSteps, __ATOMIC_ACQUIRE );
\t\t\tif( xSteps == 0 )
\t\t\t{
\t\t\t\txTaskIncrementTick();
\t\t\t\tprvTickCount++;
\t\t\t}
\t\t\telse
\t\t\t{
\t\t\t\tif( !xLocked )
\t\t\t\t{
\t\t\t\t\txSimBase = ( int64_t )prvTickCount + 1 - xSteps;
\t\t\t\t\txLocked = 1;
\t\t\t\t}
\t\t\t\twhile( ( int64_t )prvTickCount < xSimBase + xSteps )
\t\t\t\t{
\t\t\t\t\txTaskIncrementTick();
\t\t\t\t\tprvTickCount++;
\t\t\t\t}
\t\t\t}
\t\t}
'''


def _set_sysid(source: Path, sysid: dict) -> None:
    """Replace the initialisers ``static float NAME = ...f;`` of the sysid parameters."""
    text = source.read_text()
    for name, value in sysid.items():
        text, n = re.subn(rf'(static float {name} = )[^;]*;', rf'\g<1>{float(value)!r}f;',
                          text)
        if n != 1:
            raise SitlBuildError(f'{source.name}: no single "static float {name} = ...;" '
                                 f'to set (found {n})')
    source.write_text(text)


def _add_app(tree: Path, app: Path, header, generated: Path) -> None:
    """Append the app to the SITL target: its C files, include folders (the generated
    header's among them) and the switches its ``app-config`` sets."""
    name, text, dirs = header
    generated.mkdir(parents=True, exist_ok=True)
    (generated / name).write_text(text)
    lines = ['', '# the vehicle app, added by aerial_manipulator.crazyflie.sitl_build',
             'target_sources(cf2 PRIVATE', *[f'  {p}' for p in app_sources(app)],
             '  ${CF2_SITL_SRCS_DIR}/modules/src/app_handler.c)',
             'target_include_directories(cf2 PRIVATE', *[f'  {d}' for d in dirs],
             f'  {generated})',
             'target_compile_definitions(cf2 PRIVATE ' + ' '.join(APP_DEFINES) + ')',
             'set_source_files_properties(' + ' '.join(str(p) for p in app_sources(app))
             + f' PROPERTIES COMPILE_OPTIONS "-include;{COMPAT_HEADER}")']
    cmake = tree / 'sitl_make' / 'CMakeLists.txt'
    cmake.write_text(cmake.read_text() + '\n'.join(lines) + '\n')


def _run(argv: list[str], cwd: Path, log: Path) -> None:
    with open(log, 'w') as fh:
        res = subprocess.run(argv, cwd=cwd, stdout=fh, stderr=subprocess.STDOUT)
    if res.returncode != 0:
        tail = log.read_text(errors='replace').splitlines()[-25:]
        raise SitlBuildError(f'{" ".join(argv)} (in {cwd}) exited {res.returncode}; '
                             f'last lines of {log}:\n' + '\n'.join(tail))


def main(argv: list[str] | None = None) -> int:
    """``python -m aerial_manipulator.crazyflie.sitl_build [APP_DIR]``: build, print the path."""
    args = sys.argv[1:] if argv is None else argv
    try:
        print(sitl_binary(Path(args[0]) if args else None))
    except SitlBuildError as exc:
        print(f'sitl_build: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
