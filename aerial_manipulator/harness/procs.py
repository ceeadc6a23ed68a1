"""Launch-free process harness: start the package's executables, wait for the graph, stop cleanly.

What ``ros2 launch`` would do for the tests, the benchmarks and the main job, with nothing but
:mod:`subprocess`: each node is a console script from ``<prefix>/lib/aerial_manipulator/``
(exactly what ``ros2 run`` execs) started with ``--ros-args``; its stdout and stderr go to one
log file per process; readiness is decided by looking at the ROS graph (publishers and
subscribers present), never by sleeping; shutdown is SIGINT (rclpy's clean shutdown), then
SIGTERM, then SIGKILL, each after a grace period.

Children inherit this process' environment, so ``ROS_DOMAIN_ID`` and
``ROS_AUTOMATIC_DISCOVERY_RANGE`` chosen by a test fixture or the main job reach them.
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

#: Where the editable or ament install puts console scripts (setup.cfg ``script_dir``).
EXE_DIR = Path(sys.prefix) / 'lib' / 'aerial_manipulator'


class ProcessError(RuntimeError):
    """A child process died, or the graph did not come up in time; the message says which."""


def find_executable(name: str) -> str:
    """Absolute path of the package executable ``name`` (lib/aerial_manipulator/, else PATH)."""
    p = EXE_DIR / name
    if p.exists():
        return str(p)
    found = shutil.which(name)
    if found is None:
        raise ProcessError(f'executable {name!r} not found in {EXE_DIR} or on PATH')
    return found


@contextlib.contextmanager
def reserved_domain(explicit: int | None = None):
    """A DDS domain id for a run: ``explicit``, else ``ROS_DOMAIN_ID`` from the environment,
    else one reserved with ros-jazzy-domain-coordinator (as the tests do, so a benchmark or
    the main job does not talk into a running test), else 0. ``ROS_DOMAIN_ID`` and LOCALHOST
    discovery (unless chosen already) are set in ``os.environ`` for the children while the
    context lasts, and restored after it."""
    saved = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    chosen = explicit if explicit is not None else os.environ.get('ROS_DOMAIN_ID') or None
    try:
        if chosen is not None:
            os.environ['ROS_DOMAIN_ID'] = str(int(chosen))
            yield int(chosen)
            return
        try:
            from domain_coordinator import domain_id
        except ImportError:
            os.environ['ROS_DOMAIN_ID'] = '0'
            yield 0
            return
        with domain_id() as did:
            os.environ['ROS_DOMAIN_ID'] = str(did)
            yield did
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM it when the parent dies (Linux PR_SET_PDEATHSIG), so a
    killed test or main job leaves no node running on the domain."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)
    except OSError:
        pass


def _param_text(value) -> str:
    """A parameter value as the YAML text ``-p name:=value`` expects (0.0 stays a double)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_param_text(v) for v in value) + ']'
    if isinstance(value, str):   # quoted: YAML would read off / on / yes as booleans
        return "'" + value.replace("'", "''") + "'"
    return str(value)


def ros_args(*, namespace: str | None = None, node_name: str | None = None,
             params: Mapping[str, object] | None = None,
             remaps: Mapping[str, str] | None = None,
             params_file: str | os.PathLike | None = None) -> list[str]:
    """The ``--ros-args`` tail of a command line: namespace, name, remaps, params file, ``-p``."""
    out = ['--ros-args']
    if namespace:
        out += ['-r', f'__ns:={namespace}']
    if node_name:
        out += ['-r', f'__node:={node_name}']
    for src, dst in (remaps or {}).items():
        out += ['-r', f'{src}:={dst}']
    if params_file is not None:
        out += ['--params-file', str(params_file)]
    for k, v in (params or {}).items():
        out += ['-p', f'{k}:={_param_text(v)}']
    return out


def node_sections_file(path: str | os.PathLike, sections: Mapping[str, Mapping]) -> Path:
    """A ROS 2 parameter file with one section per node name (``/**/<node>``), for a
    ``composed`` process: each node gets its own parameters only. (A ``-p`` override reaches
    every node of the process; two nodes with one parameter name — sim_node's true
    ``payload_mass`` and feedforward_node's known one — then got the same value.)"""
    import yaml
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({f'/**/{name}': {'ros__parameters': dict(p)}
                                    for name, p in sections.items()}))
    return path


@dataclass
class NodeProcess:
    """One started child: its name, command line, log file and Popen handle."""

    name: str
    argv: list[str]
    log_path: Path
    popen: subprocess.Popen = field(repr=False)

    def alive(self) -> bool:
        return self.popen.poll() is None

    def log_tail(self, n_lines: int = 30) -> str:
        try:
            lines = self.log_path.read_text(errors='replace').splitlines()
        except OSError:
            return ''
        return '\n'.join(lines[-n_lines:])


class ProcessGroup:
    """Children started together and stopped together (a context manager).

    Parameters
    ----------
    log_dir : path-like
        Directory for ``<name>.log`` files (created).
    env : mapping, optional
        Environment of the children; default a copy of this process' (domain id included),
        with ``PYTHONUNBUFFERED=1`` so logs are complete when a child is killed.
    """

    def __init__(self, log_dir: str | os.PathLike, *, env: Mapping[str, str] | None = None):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        base = dict(os.environ if env is None else env)
        base['PYTHONUNBUFFERED'] = '1'
        self.env = base
        self.procs: list[NodeProcess] = []

    def __enter__(self) -> 'ProcessGroup':
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self, executable: str, *, name: str | None = None,
              args: Iterable[str] = (), **ros_kw) -> NodeProcess:
        """Start ``executable`` (a package console script) with ``args`` and ``--ros-args``.

        ``ros_kw`` goes to :func:`ros_args` (``namespace``, ``params``, ``remaps``, ...).
        """
        name = name or executable
        argv = [find_executable(executable), *args, *ros_args(**ros_kw)]
        log_path = self.log_dir / f'{name}.log'
        log = open(log_path, 'wb')  # noqa: SIM115 - owned by the child for its lifetime
        try:
            popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     preexec_fn=_die_with_parent)
        finally:
            log.close()
        proc = NodeProcess(name, argv, log_path, popen)
        self.procs.append(proc)
        return proc

    def check_alive(self) -> None:
        """Raise :class:`ProcessError` with its log tail if any child has exited."""
        for p in self.procs:
            if not p.alive():
                raise ProcessError(f'{p.name} exited with code {p.popen.returncode}; '
                                   f'log {p.log_path}:\n{p.log_tail()}')

    def stop(self, *, grace_s: float = 5.0) -> dict[str, int]:
        """SIGINT every child, then SIGTERM, then SIGKILL the stragglers; return exit codes."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            running = [p for p in self.procs if p.alive()]
            if not running:
                break
            for p in running:
                try:
                    p.popen.send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + grace_s
            for p in running:
                try:
                    p.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        return {p.name: p.popen.returncode for p in self.procs}


def wait_until(predicate: Callable[[], bool], *, spin: Callable[[float], None],
               timeout_s: float, what: str,
               group: ProcessGroup | None = None) -> None:
    """Spin (``spin(dt)``) until ``predicate()`` holds; raise ProcessError after ``timeout_s``.

    ``group``'s children are checked on the way, so a crashed node fails fast with its log.
    """
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if group is not None:
            group.check_alive()
        if time.monotonic() > deadline:
            raise ProcessError(f'timed out after {timeout_s:.1f} s waiting for {what}')
        spin(0.05)


def graph_ready(node, *, publishers: Mapping[str, int] = (),
                subscribers: Mapping[str, int] = ()) -> bool:
    """True when each topic has at least the given number of publishers / subscribers.

    Topic names are resolved against ``node``'s namespace, as its own publishers would be.
    """
    for topic, n in dict(publishers).items():
        if node.count_publishers(_resolve(node, topic)) < n:
            return False
    for topic, n in dict(subscribers).items():
        if node.count_subscribers(_resolve(node, topic)) < n:
            return False
    return True


def _resolve(node, topic: str) -> str:
    if topic.startswith('/'):
        return topic
    return node.resolve_topic_name(topic)
