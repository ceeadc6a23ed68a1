"""Helpers shared by the bag tests: run bag_record / bag_play as children, publish, compare."""
from __future__ import annotations

import signal
import subprocess
import threading
import time
from pathlib import Path

from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor

from conftest import child_env, executable


class Child:
    """A console script run as a child process, its stdout read by a thread."""

    def __init__(self, name: str, *args: str, cwd: Path | None = None) -> None:
        self.proc = subprocess.Popen([executable(name), *args], cwd=cwd, env=child_env(),
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip('\n'))

    def wait_line(self, prefix: str, timeout_s: float = 20.0) -> str:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for line in self.lines:
                if line.startswith(prefix):
                    return line
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.02)
        raise AssertionError(f'no line {prefix!r}; stdout {self.lines}, '
                             f'stderr {self.stderr_now()}')

    def stderr_now(self) -> str:
        return '' if self.proc.poll() is None else self.proc.stderr.read()

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 20.0) -> tuple[int, str]:
        """Send ``sig`` once, wait; return (exit code, stderr)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.wait(timeout_s)

    def wait(self, timeout_s: float = 20.0) -> tuple[int, str]:
        """Wait for the exit (a second signal could land while the interpreter finalises,
        when Python has restored the default action); return (exit code, stderr)."""
        rc = self.proc.wait(timeout=timeout_s)
        self._reader.join(timeout=5.0)
        return rc, self.proc.stderr.read()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def spin_until(executor: SingleThreadedExecutor, condition, timeout_s: float = 15.0) -> bool:
    """Spin ``executor`` until ``condition()`` holds; False on timeout."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if condition():
            return True
        executor.spin_once(timeout_sec=0.01)
    return condition()


def wait_subscribed(executor, publishers, timeout_s: float = 15.0) -> None:
    """Wait until every publisher has a matched subscription (the recorder's)."""
    ok = spin_until(executor, lambda: all(p.get_subscription_count() > 0 for p in publishers),
                    timeout_s)
    assert ok, 'recorder never subscribed: ' + ', '.join(
        f'{p.topic_name}={p.get_subscription_count()}' for p in publishers)


def wait_acked(publishers, timeout_s: float = 10.0) -> None:
    """Wait until reliable publishers' samples are acknowledged by every reader."""
    for p in publishers:
        assert p.wait_for_all_acked(Duration(seconds=timeout_s)), f'{p.topic_name} not acked'


def make_executor(context, *nodes) -> SingleThreadedExecutor:
    ex = SingleThreadedExecutor(context=context)
    for n in nodes:
        ex.add_node(n)
    return ex
