"""A self-reconnecting reader of a motion-capture system through ``motioncapture`` (ROS-free).

libmotioncapture (IMRCLab; PyPI ``motioncapture``) connects with
``motioncapture.connect(type, options)`` — every option a string, ``hostname`` among them —
and then blocks in ``waitForNextFrame()`` until the system sends a frame; ``rigidBodies``
maps each tracked body's name to its position (m) and rotation (w, x, y, z). Its 1.1 binding
gives no frame time, so each frame is stamped with ``now_ns()`` when it arrived.

Some backends block inside ``connect`` or ``waitForNextFrame`` for as long as the system is
unreachable (the Vicon and OptiTrack clients on a host that does not answer), holding the
GIL: in-process, that froze the whole node, signals included. So every connection is a child
process (``python -m aerial_manipulator.lab.mocap_stream TYPE OPTIONS_JSON``, :func:`serve`)
that writes one JSON line per frame, and the manager thread only watches it: a child that
exited (its last ``error:`` line on stderr is the reason), or sent no frame for
``frame_timeout_s``, is killed and a new one starts after the :class:`~.mocap_frames.Backoff`
delay. Everything is reported through
:attr:`MocapStream.events` (``connected``, ``lost``, ``connect_failed`` with the reason);
frames go to the ``on_frame`` callback from the worker thread.
"""
from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

from aerial_manipulator.lab.mocap_frames import Backoff


@dataclass(frozen=True)
class StreamEvent:
    kind: str          # 'connected', 'lost', 'connect_failed'
    detail: str = ''


@dataclass
class StreamStatus:
    state: str = 'connecting'
    connects: int = 0
    losses: int = 0
    failed_attempts: int = 0
    frames: int = 0
    last_error: str = ''


class _Worker:
    """One connection: a child process running :func:`serve`, its frames read on a thread."""

    def __init__(self, stream: 'MocapStream') -> None:
        self.stream = stream
        self.abandoned = False
        self.connected = threading.Event()
        self.error: str | None = None
        self.done = threading.Event()
        self.last_frame = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, '-m', __name__, stream.type, json.dumps(stream.options)],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, bufsize=1)
        threading.Thread(target=self._run, name='MocapWorker', daemon=True).start()

    def abandon(self) -> None:
        """Stop delivering and end the child (SIGKILL: a blocked native call ignores less)."""
        self.abandoned = True
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()

    def _run(self) -> None:
        s = self.stream
        try:
            for line in self.proc.stdout:
                if self.abandoned:
                    break
                if line.startswith(CONNECTED):
                    self.last_frame = time.monotonic()
                    self.connected.set()
                    continue
                stamp = s.now_ns()
                try:
                    raw = json.loads(line)
                except ValueError:      # not a frame: a line a native client printed
                    continue
                bodies = {n: (tuple(v[0:3]), tuple(v[3:7])) for n, v in raw.items()}
                self.last_frame = time.monotonic()
                s.status.frames += 1
                s.on_frame(stamp, bodies)
        finally:
            err = self.proc.stderr.read().strip() if self.proc.wait() is not None else ''
            lines = [ln for ln in err.splitlines() if ln.startswith(ERROR)]
            self.error = (lines[-1].removeprefix(ERROR).strip() if lines else
                          f'the motioncapture client exited ({self.proc.returncode})')
            self.done.set()


class MocapStream:
    """Frames of ``type`` at ``options['hostname']`` to ``on_frame(stamp_ns, bodies)``.

    ``bodies`` maps name → (position (3,) m, quaternion (w, x, y, z)) in the system's own
    axes. ``connect_timeout_s``: a connection not up by then counts as failed;
    ``frame_timeout_s``: silence after which a connection counts as lost.
    """

    def __init__(self, type_: str, options: dict[str, str], on_frame, *, now_ns=time.time_ns,
                 connect_timeout_s: float = 5.0, frame_timeout_s: float = 1.0,
                 backoff: Backoff | None = None, notify=None) -> None:
        self.type, self.options = type_, dict(options)
        self.on_frame, self.now_ns = on_frame, now_ns
        self.connect_timeout_s, self.frame_timeout_s = connect_timeout_s, frame_timeout_s
        self.backoff = backoff or Backoff(0.5, 5.0)
        self.events: queue.Queue[StreamEvent] = queue.Queue()
        self.status = StreamStatus()
        self._notify = notify or (lambda: None)
        self._stop = threading.Event()
        self._first = threading.Event()
        self._first_error = ''
        self._thread: threading.Thread | None = None

    def start(self) -> 'MocapStream':
        self._thread = threading.Thread(target=self._manage, name='MocapStream', daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def wait_first(self, timeout_s: float) -> str:
        """'' once the first connection is up; else why not (the first attempt's error)."""
        if not self._first.wait(timeout_s):
            return f'no connection within {timeout_s:g} s'
        return self._first_error

    def _event(self, kind: str, detail: str = '') -> None:
        self.events.put(StreamEvent(kind, detail))
        self._notify()

    def _manage(self) -> None:
        while not self._stop.is_set():
            worker = _Worker(self)
            why = self._await_connection(worker)
            if why:
                worker.abandon()
                self.status.failed_attempts += 1
                self.status.last_error = why
                self.status.state = 'disconnected'
                if not self._first.is_set():
                    self._first_error = why
                    self._first.set()
                self._event('connect_failed', why)
                self._stop.wait(self.backoff.next())
                continue
            self.backoff.reset()
            self.status.state = 'connected'
            self.status.connects += 1
            self._first.set()
            self._event('connected', f'{self.type} at {self.options.get("hostname", "")}')
            why = self._watch(worker)
            worker.abandon()
            if self._stop.is_set():
                break
            self.status.losses += 1
            self.status.last_error = why
            self.status.state = 'disconnected'
            self._event('lost', why)
            self._stop.wait(self.backoff.next())

    def _await_connection(self, worker: _Worker) -> str:
        end = time.monotonic() + self.connect_timeout_s
        while not worker.connected.wait(0.02):
            if worker.done.is_set():
                return worker.error or 'the connection ended'
            if self._stop.is_set():
                return 'stopped'
            if time.monotonic() > end:
                return f'no connection within {self.connect_timeout_s:g} s'
        return ''

    def _watch(self, worker: _Worker) -> str:
        while not self._stop.wait(0.02):
            if worker.done.is_set():
                return worker.error or 'the connection ended'
            silence = time.monotonic() - worker.last_frame
            if silence > self.frame_timeout_s:
                return f'no frame for {silence:.1f} s'
        return 'stopped'


CONNECTED = 'connected'
ERROR = 'error:'


def serve(type_: str, options: dict[str, str], out=None) -> int:
    """The child: connect, then one JSON line per frame, ``{name: [x, y, z, qw, qx, qy, qz]}``
    (m; the system's axes). A failure prints ``error: <why>`` on stderr, exit code 1.

    The native clients print to the process's stdout (the OptiTrack one: "Using unicast from
    server ..."), so with no ``out`` the frames go to a duplicate of stdout and file
    descriptor 1 itself is pointed at stderr: nothing but frames reaches the pipe."""
    import motioncapture
    if out is None:
        out = os.fdopen(os.dup(sys.stdout.fileno()), 'w', buffering=1)
        os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    try:
        conn = motioncapture.connect(type_, options)
        print(CONNECTED, file=out, flush=True)
        while True:
            conn.waitForNextFrame()
            frame = {n: [float(v) for v in rb.position] +
                     [rb.rotation.w, rb.rotation.x, rb.rotation.y, rb.rotation.z]
                     for n, rb in conn.rigidBodies.items()}
            print(json.dumps(frame), file=out, flush=True)
    except (BrokenPipeError, KeyboardInterrupt):
        return 0
    except Exception as exc:       # the native client's RuntimeError: the reason, one line
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f'{ERROR} {why}', file=sys.stderr, flush=True)
        return 1


if __name__ == '__main__':
    sys.exit(serve(sys.argv[1], json.loads(sys.argv[2])))
