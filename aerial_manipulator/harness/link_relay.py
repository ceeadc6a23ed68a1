"""A user-space radio link: a layer-2 relay that delays, jitters and drops Ethernet frames.

Stands in for ``tc qdisc add dev ... root netem delay D J loss L`` on kernels built without
``sch_netem`` ("Specified qdisc kind is unknown"). It runs in the ``link`` namespace of
:class:`aerial_manipulator.harness.netns.TestHosts` (``relayed=True``), between two veth ends
``la`` and ``lb`` that have no address: it reads every frame arriving on one end with a raw
``AF_PACKET`` socket and writes it, after its delay, out of the other. Both hosts sit in one
/24 and see each other directly — ARP, DDS multicast discovery and unicast data all cross the
relay unchanged, so the DDS participants need no configuration for it (unlike a UDP proxy,
which would have to rewrite the locators inside RTPS packets).

Per frame and direction, independently:

* lost with probability ``loss`` (Bernoulli, as netem's ``loss random``);
* otherwise delivered after ``delay + U(−jitter, +jitter)`` (uniform, netem's default
  distribution), clipped at 0, and never before the frame ahead of it in the same direction
  — the link stays in order, as the Crazyradio's does (netem with jitter can reorder).

The relay's own cost (one Python loop, a ``select`` per wake-up) is part of what it adds;
:mod:`aerial_manipulator.bench.link` measures it at ``delay 0`` as the baseline.

Stats: a JSON file (``--stats``) written at start (the readiness signal), every 0.5 s and at
exit: frames in / forwarded / dropped per direction and the mean added delay, ms.

UDP checksums: a frame sent by a host whose veth offloads checksums arrives here with only the
pseudo-header sum in its UDP checksum field (the kernel would complete it on a real NIC); the
relay completes IPv4/UDP checksums by writing 0 ("no checksum", RFC 768), which every IPv4
stack accepts, so the receiver does not drop what a NIC would have fixed.
"""
from __future__ import annotations

import argparse
import json
import random
import select
import signal
import socket
import struct
import time
from collections import deque
from pathlib import Path

ETH_P_ALL = 0x0003
PACKET_OUTGOING = 4
ETH_HEADER = 14


class Direction:
    """Frames from one interface to the other: a FIFO of (due time s, frame) and counters."""

    def __init__(self, name: str, out_sock: socket.socket) -> None:
        self.name = name
        self.out = out_sock
        self.queue: deque[tuple[float, bytes]] = deque()
        self.last_due = 0.0
        self.frames_in = self.forwarded = self.dropped = 0
        self.delay_sum_s = 0.0

    def push(self, now: float, frame: bytes, *, delay_s: float, loss: float,
             rng: random.Random) -> None:
        self.frames_in += 1
        if loss > 0.0 and rng.random() < loss:
            self.dropped += 1
            return
        due = max(now + delay_s, self.last_due)
        self.last_due = due
        self.delay_sum_s += due - now
        self.queue.append((due, frame))

    def flush(self, now: float) -> None:
        q = self.queue
        while q and q[0][0] <= now:
            _, frame = q.popleft()
            try:
                self.out.send(frame)
                self.forwarded += 1
            except OSError:
                self.dropped += 1

    def stats(self) -> dict:
        kept = self.frames_in - self.dropped
        return {'frames_in': self.frames_in, 'forwarded': self.forwarded,
                'dropped': self.dropped,
                'mean_added_delay_ms': 1e3 * self.delay_sum_s / kept if kept else 0.0}


def fix_udp_checksum(frame: bytes) -> bytes:
    """``frame`` with its IPv4/UDP checksum set to 0 (none); other frames unchanged."""
    if len(frame) < ETH_HEADER + 28 or frame[12:14] != b'\x08\x00':
        return frame
    ihl = (frame[ETH_HEADER] & 0x0F) * 4
    if frame[ETH_HEADER + 9] != 17:        # not UDP
        return frame
    frag = struct.unpack_from('!H', frame, ETH_HEADER + 6)[0]
    if frag & 0x1FFF:                      # a later fragment carries no UDP header
        return frame
    off = ETH_HEADER + ihl + 6
    return frame[:off] + b'\x00\x00' + frame[off + 2:]


def _open(ifname: str) -> socket.socket:
    s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
    s.bind((ifname, 0))
    s.setblocking(False)
    return s


class Relay:
    """The two-way relay between interfaces ``a`` and ``b`` (see the module doc)."""

    def __init__(self, a: str, b: str, *, delay_ms: float, jitter_ms: float, loss: float,
                 seed: int) -> None:
        if not (delay_ms >= 0.0 and jitter_ms >= 0.0 and 0.0 <= loss < 1.0):
            raise ValueError(f'need delay_ms >= 0, jitter_ms >= 0, 0 <= loss < 1; got '
                             f'{delay_ms!r}, {jitter_ms!r}, {loss!r}')
        self.delay_s, self.jitter_s, self.loss = delay_ms * 1e-3, jitter_ms * 1e-3, loss
        self.rng = random.Random(seed)
        self.sa, self.sb = _open(a), _open(b)
        self.dirs = {self.sa: Direction(f'{a}->{b}', self.sb),
                     self.sb: Direction(f'{b}->{a}', self.sa)}
        self.running = True

    def _delay(self) -> float:
        if self.jitter_s == 0.0:
            return self.delay_s
        return max(0.0, self.delay_s + self.rng.uniform(-self.jitter_s, self.jitter_s))

    def _read(self, sock: socket.socket) -> None:
        """Drain ``sock``; each frame's delay counts from when it was read, never earlier: a
        frame that arrived while this loop ran (or while the process was descheduled after
        ``select``) would otherwise be due up to that long too soon, and the relay's
        delay would be shorter than the one asked for."""
        d = self.dirs[sock]
        for _ in range(256):
            try:
                frame, addr = sock.recvfrom(65536)
            except BlockingIOError:
                return
            if addr[2] == PACKET_OUTGOING:   # our own sends, seen on the way out
                continue
            d.push(time.monotonic(), fix_udp_checksum(frame), delay_s=self._delay(),
                   loss=self.loss, rng=self.rng)

    def run(self, stats_path: Path) -> None:
        """Relay until SIGTERM/SIGINT; stats to ``stats_path``."""
        self.write_stats(stats_path)
        next_stats = time.monotonic() + 0.5
        socks = [self.sa, self.sb]
        while self.running:
            now = time.monotonic()
            dues = [d.queue[0][0] for d in self.dirs.values() if d.queue]
            timeout = max(0.0, min(dues) - now) if dues else 0.1
            try:
                ready, _, _ = select.select(socks, [], [], min(timeout, 0.1))
            except InterruptedError:
                continue
            now = time.monotonic()
            for s in ready:
                self._read(s)
            for d in self.dirs.values():
                d.flush(now)
            if now >= next_stats:
                self.write_stats(stats_path)
                next_stats = now + 0.5
        self.write_stats(stats_path)

    def write_stats(self, path: Path) -> None:
        data = {'delay_ms': self.delay_s * 1e3, 'jitter_ms': self.jitter_s * 1e3,
                'loss': self.loss, **{d.name: d.stats() for d in self.dirs.values()}}
        tmp = path.with_suffix('.tmp')
        tmp.write_text(json.dumps(data))
        tmp.replace(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--a', required=True, help='first interface (e.g. la)')
    ap.add_argument('--b', required=True, help='second interface (e.g. lb)')
    ap.add_argument('--delay-ms', type=float, default=0.0, help='one-way delay, ms')
    ap.add_argument('--jitter-ms', type=float, default=0.0, help='± uniform jitter, ms')
    ap.add_argument('--loss', type=float, default=0.0, help='frame loss probability')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--stats', required=True, type=Path, help='JSON stats file')
    args = ap.parse_args(argv)
    relay = Relay(args.a, args.b, delay_ms=args.delay_ms, jitter_ms=args.jitter_ms,
                  loss=args.loss, seed=args.seed)

    def stop(*_):
        relay.running = False
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    relay.run(args.stats)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
