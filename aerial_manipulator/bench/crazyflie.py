"""Benchmark of the Crazyflie link over UDP loopback: app-channel round trip and log rates.

Runs a virtual Crazyflie (simulator behind it, real time) and, in the same run:

1. **baseline** — round trip of a 16-byte datagram to a bare UDP echo thread;
2. **CRTP echo** — the same through the virtual Crazyflie's link-echo service (raw socket);
3. **app channel** — an augmentation packet with "ack requested" sent through cflib's
   ``appchannel.send_packet``, timed until cflib delivers the vehicle app's ack;
4. **log blocks** — the bridge's log plan through cflib for a few seconds: per block, the
   achieved rate on vehicle timestamps and the wall-clock inter-arrival median and p99.

Prints median and p99 (ms) and the ratio against the baseline. Usage::

    python -m aerial_manipulator.bench.crazyflie [--packets 500] [--log-seconds 5]
"""
from __future__ import annotations

import argparse
import socket
import tempfile
import threading
import time

import numpy as np

from aerial_manipulator.crazyflie import appchannel_packet as ap
from aerial_manipulator.crazyflie import protocol as p
from aerial_manipulator.crazyflie.log_plan import bridge_plan
from aerial_manipulator.crazyflie.sim_backend import SimBackend
from aerial_manipulator.crazyflie.virtual import VirtualCrazyflie
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.simulator import Simulator
from aerial_manipulator.vehicle_config import load_vehicle_config


def _stats(samples_s) -> tuple[float, float]:
    ms = np.asarray(samples_s) * 1e3
    return float(np.median(ms)), float(np.percentile(ms, 99))


def _echo_server(sock: socket.socket, stop: threading.Event) -> None:
    sock.settimeout(0.1)
    while not stop.is_set():
        try:
            data, peer = sock.recvfrom(64)
            sock.sendto(data, peer)
        except socket.timeout:
            pass


def udp_round_trips(address, payload: bytes, n: int) -> list[float]:
    """Round-trip times (s) of ``n`` datagrams to ``address``, one at a time."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(address)
    sock.settimeout(1.0)
    out = []
    try:
        for _ in range(n):
            t = time.perf_counter()
            sock.send(payload)
            sock.recv(64)
            out.append(time.perf_counter() - t)
    finally:
        sock.close()
    return out


def baseline_round_trips(n: int) -> list[float]:
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(('127.0.0.1', 0))
    stop = threading.Event()
    thread = threading.Thread(target=_echo_server, args=(server, stop), daemon=True)
    thread.start()
    try:
        return udp_round_trips(server.getsockname(), bytes(16), n)
    finally:
        stop.set()
        thread.join()
        server.close()


def app_round_trips(cf, n: int) -> list[float]:
    """Send ``n`` ack-requested augmentation packets through cflib; RTT of each ack (s)."""
    acks: dict[int, float] = {}
    got = threading.Event()

    def on_packet(data) -> None:
        acks[ap.decode_ack(bytes(data)).seq] = time.perf_counter()
        got.set()

    cf.appchannel.packet_received.add_callback(on_packet)
    out = []
    for seq in range(1, n + 1):
        got.clear()
        data = ap.encode_command(ap.AugmentationCommand(seq, (0.0, 0.01, 0.0), (0.0, 0.0),
                                                        ack_requested=True))
        t = time.perf_counter()
        cf.appchannel.send_packet(data)
        if got.wait(1.0) and seq in acks:
            out.append(acks[seq] - t)
    cf.appchannel.packet_received.remove_callback(on_packet)
    return out


def log_rates(cf, seconds: float) -> dict[str, tuple[float, float, float]]:
    """Per block of the bridge's plan: (vehicle-time rate Hz, wall interval median, p99 ms)."""
    from cflib.crazyflie.log import LogConfig
    arrivals: dict[str, list[tuple[float, int]]] = {}
    confs = []
    for block in bridge_plan():
        conf = LogConfig(block.name, block.period_ms)
        for name, fetch in block.variables:
            conf.add_variable(name, fetch)
        arrivals[block.name] = []
        conf.data_received_cb.add_callback(
            lambda ts, data, c, key=block.name: arrivals[key].append((time.perf_counter(), ts)))
        cf.log.add_config(conf)
        conf.start()
        confs.append(conf)
    time.sleep(seconds)
    for conf in confs:
        conf.stop()
    out = {}
    for name, rows in arrivals.items():
        if len(rows) < 3:
            out[name] = (float('nan'),) * 3
            continue
        wall, ts = np.array(rows).T
        rate = (len(ts) - 1) / ((ts[-1] - ts[0]) * 1e-3)
        out[name] = (rate, *_stats(np.diff(wall)))
    return out


def main(argv=None) -> None:
    ap_ = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap_.add_argument('--packets', type=int, default=500)
    ap_.add_argument('--log-seconds', type=float, default=5.0)
    args = ap_.parse_args(argv)
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    cflib.crtp.init_drivers()
    sim = Simulator(load_vehicle_config(), load_sim_config(), seed=0)
    base = _stats(baseline_round_trips(args.packets))
    print(f'baseline  raw UDP echo RTT        median {base[0]:.3f} ms  p99 {base[1]:.3f} ms')
    with VirtualCrazyflie(SimBackend(sim), port=0) as vcf:
        echo = _stats(udp_round_trips(vcf.address, p.packet(p.Port.LINK, 0, bytes(15)),
                                      args.packets))
        print(f'CRTP link echo RTT (raw socket)   median {echo[0]:.3f} ms  p99 {echo[1]:.3f} ms'
              f'  ratio {echo[0] / base[0]:.1f}x')
        cache = tempfile.mkdtemp(prefix='cf_toc_')
        with SyncCrazyflie(vcf.uri, cf=Crazyflie(rw_cache=cache)) as scf:
            scf.wait_for_params()
            app = _stats(app_round_trips(scf.cf, args.packets))
            print(f'app-channel packet -> ack (cflib) median {app[0]:.3f} ms  p99 {app[1]:.3f} ms'
                  f'  ratio {app[0] / base[0]:.1f}x')
            for name, (rate, med, p99) in log_rates(scf.cf, args.log_seconds).items():
                print(f'log block {name:6s} {rate:6.1f} Hz (vehicle time); wall interval '
                      f'median {med:.2f} ms p99 {p99:.2f} ms')


if __name__ == '__main__':
    main()
