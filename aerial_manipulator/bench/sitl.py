"""Benchmark: the real-time factor the SITL hub sustains at 1 kHz, and CPU per process.

    python -m aerial_manipulator.bench.sitl [--seconds N] [--stock] [--rtf R]
        [--graph [--l1-unapplied] [--log-dir DIR]]

Runs the SITL firmware (with the vehicle app; ``--stock``: without) behind
:class:`~aerial_manipulator.crazyflie.sitl_hub.SitlHub` in two phases of ``--seconds`` each:
(1) landed, the hub alone with the firmware; (2) flying a 1 m hover through plain cflib in
this process with the bridge's link load (extpose at 100 Hz from the room's Vicon, position
setpoints at 50 Hz, one 100 Hz log block). Per 1 s window of wall time it takes the
real-time factor (simulated / wall seconds) and prints median and p5 (the slow end), the
hub's resyncs (lag dropped), the CPU share of the hub's thread and of the firmware process
(from ``/proc``, per wall second), and the firmware's own clock rate (its log timestamps
against the wall clock, flying phase). The load average is printed before and after: on a
shared host every figure moves with it. ``--rtf R`` paces the hub at R × the wall clock
(0 < R ≤ 1).

``--graph`` measures instead the whole ground station as processes — ``virtual_crazyflie``
with the SITL firmware, ``bridge_node`` and the ground graph — hovering at 1 m:
:mod:`aerial_manipulator.bench.sitl_graph`.
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

_TICK = os.sysconf('SC_CLK_TCK')


def cpu_s(path: str) -> float:
    """utime + stime of a /proc stat file, s."""
    fields = Path(path).read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICK


def p5(values) -> float:
    """The 5th percentile (the slow end) of ``values``: the sorted value at index
    ceil(0.05 n) - 1 (the smallest of fewer than 20)."""
    v = sorted(values)
    return v[max(0, math.ceil(0.05 * len(v)) - 1)]


class _Sampler:
    """Per-second windows of sim time, resyncs and CPU of the hub thread and the firmware."""

    def __init__(self, hub) -> None:
        self.hub = hub
        self.rows: list[tuple[float, float, int, float, float]] = []

    def run(self, seconds: float) -> None:
        hub = self.hub
        thread_stat = f'/proc/{os.getpid()}/task/{hub.native_id}/stat'
        fw_stat = f'/proc/{hub.pid}/stat'
        last = (time.monotonic(), hub.sim.time_s, hub.stats.resyncs, cpu_s(thread_stat),
                cpu_s(fw_stat))
        end = last[0] + seconds
        while last[0] < end:
            time.sleep(1.0)
            now = (time.monotonic(), hub.sim.time_s, hub.stats.resyncs, cpu_s(thread_stat),
                   cpu_s(fw_stat))
            dw = now[0] - last[0]
            self.rows.append(((now[1] - last[1]) / dw, dw, now[2] - last[2],
                              (now[3] - last[3]) / dw, (now[4] - last[4]) / dw))
            last = now

    def report(self, name: str) -> str:
        rtf = [r[0] for r in self.rows]
        return (f'{name:8s} RTF median {statistics.median(rtf):.3f}  p5 {p5(rtf):.3f}  '
                f'resyncs {sum(r[2] for r in self.rows)} in {len(self.rows)} s  '
                f'CPU hub thread {100 * statistics.median(r[3] for r in self.rows):.0f} %  '
                f'firmware {100 * statistics.median(r[4] for r in self.rows):.0f} %')


def _fly(hub, seconds: float, tmp: Path) -> tuple[str, str]:
    from aerial_manipulator.tools.sitl_controllers import GroundDriver
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    cflib.crtp.init_drivers()
    stamps: list[tuple[float, int, float]] = []
    with SyncCrazyflie(hub.uri, cf=Crazyflie(rw_cache=str(tmp / 'toc'))) as scf:
        cf = scf.cf
        lc = LogConfig('bench', period_in_ms=10)
        for name in ('stateEstimate.z', 'gyro.x', 'gyro.y', 'gyro.z', 'acc.z'):
            lc.add_variable(name)
        lc.data_received_cb.add_callback(
            lambda ts, d, _: stamps.append((time.monotonic(), ts, d['stateEstimate.z'])))
        cf.log.add_config(lc)
        lc.start()
        driver = GroundDriver(cf, lambda: hub.latest.get('pose'), (0.0, 0.0, 1.0)).start()
        time.sleep(1.0)
        cf.platform.send_arming_request(True)
        time.sleep(3.0)                                   # take off, settle
        sampler = _Sampler(hub)
        first = len(stamps)
        sampler.run(seconds)
        driver.stop()
        lc.stop()
    window = stamps[first:]
    rate = (window[-1][1] - window[0][1]) / 1000.0 / (window[-1][0] - window[0][0])
    z = statistics.median(w[2] for w in window)
    return sampler.report('flying'), (f'firmware clock {rate:.3f} s per wall s (log stamps), '
                                      f'median estimated height {z:.2f} m')


def main(argv=None) -> int:
    import warnings
    from aerial_manipulator.crazyflie import sitl_build, sitl_protocol
    from aerial_manipulator.crazyflie.sitl_hub import SitlHub
    from aerial_manipulator.firmware_app.native import FIRMWARE_DIR
    from aerial_manipulator.sim.config import load_sim_config
    from aerial_manipulator.sim.simulator import Simulator
    from aerial_manipulator.vehicle_config import load_vehicle_config
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--stock', action='store_true', help='the stock firmware (stock PID)')
    ap.add_argument('--rtf', type=float, default=1.0,
                    help='real-time factor of the hub, 0 < R <= 1 (the firmware keeps its time)')
    ap.add_argument('--graph', action='store_true',
                    help='virtual_crazyflie, bridge_node and the ground graph as processes')
    ap.add_argument('--l1-unapplied', action='store_true',
                    help='--graph: l1_node runs, its output is not sent to the vehicle')
    ap.add_argument('--log-dir', help='--graph: keep the processes\' logs in this folder')
    args = ap.parse_args(argv)
    if not 0.0 < args.rtf <= 1.0:
        ap.error(f'--rtf must be in (0, 1], got {args.rtf!r}')
    if args.seconds < 1.0:
        ap.error(f'--seconds must be at least 1 (one 1 s window), got {args.seconds!r}')
    if args.graph and args.stock:
        ap.error('--graph flies the app build (the bridge needs amctl/amapp); --stock is for '
                 'the hub alone')
    warnings.simplefilter('ignore')
    if args.graph:
        from aerial_manipulator.bench import sitl_graph
        return sitl_graph.run(args.seconds, args.rtf, args.log_dir,
                              not args.l1_unapplied)
    vcfg = load_vehicle_config()
    sysid = sitl_protocol.vehicle_sysid(vcfg)
    binary = sitl_build.sitl_binary(None if args.stock else FIRMWARE_DIR, sysid=sysid,
                                    vcfg=vcfg)
    print(f'load average before {os.getloadavg()}, {os.cpu_count()} CPUs; {binary}')
    holder: dict = {}
    sim = Simulator(vcfg, load_sim_config(), seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        hub = SitlHub(sim, binary, sysid, cflib_port=0, log_path=Path(tmp) / 'fw.log',
                      real_time_factor=args.rtf,
                      on_mocap=lambda pose: holder.__setitem__('pose', pose))
        hub.latest = holder
        with hub:
            if not hub.wait_ready(60.0):
                print(f'the firmware did not calibrate: {hub.stats}')
                return 1
            landed = _Sampler(hub)
            landed.run(args.seconds)
            print(landed.report('landed'))
            for line in _fly(hub, args.seconds, Path(tmp)):
                print(line)
            print(f'hub {hub.stats}')
    print(f'load average after {os.getloadavg()}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
