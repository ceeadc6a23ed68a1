"""Benchmark: the closed loop across a degraded link — pitch error and L1 against link delay.

Deployment of :mod:`aerial_manipulator.harness.split_flight`: ``sim_node`` on host ``a``, the
ground nodes on host ``b``, DDS (UDPv4, SUBNET discovery) between them through the ``link``
namespace of :class:`~aerial_manipulator.harness.netns.TestHosts`. The link's one-way delay,
jitter and loss come from ``tc netem`` on the hosts' interfaces where the kernel has it, else
from the user-space relay :mod:`aerial_manipulator.harness.link_relay` (this machine: no
``sch_netem``) — the program prints which.

Time base: the simulation is *paced* at ``--rtf`` × real time (``real_time_factor`` r), not in
lockstep — in lockstep the simulator waits for the answers and no delay could reach the loop.
Paced, a wall-clock delay D on the link is a delay r·D in sim time, so to put d of sim-time
delay in the link the relay is set to d / r (jitter likewise); what the graph itself takes
(processes, DDS) is in the loop too, ×r. Loss is per frame, independent of r. Each point
reports the measured round trip (sim_node: ``imu`` published → answer stamped with it
received, median, in wall ms and ×r in sim ms).

Points: added one-way delay 0, 5, 10, 20 ms (sim time), then 5 ± 2 ms with 2 % loss (the
radio-like case). At each point the run is flown twice: the plain feedforward, and the
feedforward with latency compensation (:mod:`aerial_manipulator.control.latency`) whose
horizon is the loop latency *measured* in the plain run — its round trip ×r (the radio's
one-way latency cancels: see :func:`measured_horizon_s`). Printed per run:
RMS and peak pitch error (deg) over the mission, RMS and peak of L1's σ̂ (N·m), the ratio of
the RMS pitch error to the 0 ms plain run's (the baseline, measured in the same program run),
and the relay's drop count. The figure goes to ``--out`` (default out/link/degradation.png),
the numbers to ``degradation.json`` beside it.

    python -m aerial_manipulator.bench.link [--rtf 0.05] [--stop 2.5] [--quick]
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import time
from dataclasses import replace
from pathlib import Path

from aerial_manipulator.harness import netns
from aerial_manipulator.harness.split_flight import SplitFlight, fly_split

DELAYS_MS = (0.0, 5.0, 10.0, 20.0)
RADIO_CASE = (5.0, 2.0, 0.02)          # delay ms, jitter ms, loss: the radio-like point
ANSWER = '/cf1/control/feedforward'


def sim_radio_latency_s() -> float:
    """The simulated radio's one-way latency (config/sim.yaml), s."""
    from aerial_manipulator.sim.config import default_sim_config_path, load_sim_config
    return load_sim_config(default_sim_config_path()).radio.latency_s


def run_point(hosts: netns.TestHosts, flight: SplitFlight, *, delay_ms: float,
              jitter_ms: float = 0.0, loss: float = 0.0, domain_id: int, out_dir: Path,
              seed: int = 0) -> dict:
    """One run with the link degraded by sim-time ``delay_ms`` ± ``jitter_ms`` and ``loss``."""
    r = flight.real_time_factor
    out_dir.mkdir(parents=True, exist_ok=True)
    stats = out_dir / 'relay.json'
    relay = hosts.start_relay(delay_ms=delay_ms / r, jitter_ms=jitter_ms / r, loss=loss,
                              seed=seed, stats_path=stats, log_path=out_dir / 'relay.log')
    env = netns.dds_env(os.environ, discovery='subnet', domain_id=domain_id)
    try:
        res = fly_split(hosts, flight, env_a=env, env_b=env, out_dir=out_dir)
    finally:
        relay.terminate()
        relay.wait(timeout=10)
    link = json.loads(stats.read_text())
    diag = res['sim_diagnostics']
    rtt_wall_ms = float(diag.get(f'value.latency_ms.{ANSWER}.median', 'nan'))
    res.update(delay_ms=delay_ms, jitter_ms=jitter_ms, loss=loss, relay=link,
               rtt_wall_ms=rtt_wall_ms, rtt_sim_ms=rtt_wall_ms * r,
               rtt_p99_sim_ms=float(diag.get(f'value.latency_ms.{ANSWER}.p99', 'nan')) * r,
               dropped=sum(v['dropped'] for k, v in link.items() if '->' in k))
    return res


def measured_horizon_s(plain: dict) -> float:
    """The horizon for a run like ``plain``: its measured round trip ×r, sim s.

    Not plus the radio's latency: the servo command crosses the same radio as the torque, so
    the real arm already lags the feedforward's servo estimate (which starts each command at
    its stamp) by that latency, and the two cancel.
    """
    return min(0.2, plain['rtt_sim_ms'] * 1e-3)


def _line(tag: str, res: dict, base_rms: float | None) -> str:
    m = res['metrics'] or {}
    rms = m.get('rms_pitch_error_deg', float('nan'))
    ratio = rms / base_rms if base_rms else float('nan')
    sig = res['sigma_hat_rms_nm']
    return (f'{res["delay_ms"]:5.1f} ±{res["jitter_ms"]:3.1f} {100 * res["loss"]:4.1f}% '
            f'{tag:>13} {res["flight"]["latency_compensation_s"] * 1e3:6.2f} '
            f'{res["rtt_sim_ms"]:7.2f} {res["rtt_p99_sim_ms"]:7.2f} {rms:8.3f} '
            f'{m.get("peak_pitch_error_deg", float("nan")):8.3f} {ratio:6.2f} '
            f'{(sig if sig is not None else float("nan")):9.5f} {res["dropped"]:6d}'
            f'{"  CRASHED" if res["crashed"] else ""}')


HEADER = ('delay ±jit loss          run  h[ms] rtt[ms] p99[ms] rmsθ[°] peakθ[°]  ratio '
          ' σ̂rms[N·m] drops')


def study(flight: SplitFlight, *, out: Path, points, domain_id: int) -> list[dict]:
    """Fly every point plain and compensated; print as it goes; return the results."""
    rows: list[dict] = []
    base = None
    print(HEADER, flush=True)
    with netns.TestHosts(relayed=True) as hosts:
        for k, (d, j, loss) in enumerate(points):
            plain = run_point(hosts, flight, delay_ms=d, jitter_ms=j, loss=loss,
                              domain_id=domain_id, out_dir=out / f'p{k}_plain', seed=k)
            if base is None and plain['metrics']:
                base = plain['metrics']['rms_pitch_error_deg']
            print(_line('plain', plain, base), flush=True)
            comp_flight = replace(flight, latency_compensation_s=measured_horizon_s(plain))
            comp = run_point(hosts, comp_flight, delay_ms=d, jitter_ms=j, loss=loss,
                             domain_id=domain_id, out_dir=out / f'p{k}_comp', seed=k)
            print(_line('compensated', comp, base), flush=True)
            rows += [plain, comp]
    return rows


def figure(rows: list[dict], path: Path) -> None:
    """RMS and peak pitch error (and L1's σ̂ RMS, when it ran) against added delay, plain vs
    compensated; the radio-like lossy point marked apart."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    with_l1 = any(r['sigma_hat_rms_nm'] for r in rows)
    panels = [('rms_pitch_error_deg', 'RMS pitch error [deg]'),
              ('peak_pitch_error_deg', 'peak pitch error [deg]')]
    if with_l1:
        panels.append(('sigma_hat_rms_nm', 'RMS of L1 σ̂ (pitch) [N·m]'))
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4))
    for ax, (key, label) in zip(axes, panels):
        for tag, comp, mk in (('plain feedforward', False, 'o-'), ('compensated', True, 's--')):
            mine = [r for r in rows if r['metrics']
                    and (r['flight']['latency_compensation_s'] > 0) == comp]
            value = (lambda r: r[key]) if key == 'sigma_hat_rms_nm' else \
                (lambda r: r['metrics'][key])
            clean = [r for r in mine if r['loss'] == 0.0]
            ax.plot([r['delay_ms'] for r in clean], [value(r) for r in clean], mk, label=tag)
            for r in (r for r in mine if r['loss'] > 0.0):
                ax.plot(r['delay_ms'], value(r), '+' if comp else 'x', ms=10, color='k',
                        label=f'{tag}, ±{r["jitter_ms"]:g} ms, {100 * r["loss"]:g} % loss')
        ax.set_xlabel('added one-way link delay [ms, sim time]')
        ax.set_ylabel(label)
        ax.grid(True)
        ax.legend(fontsize=7)
    fig.suptitle('Closed loop split across two hosts (relayed veth): degradation with link delay')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def _exit_cleanly(signum, _frame) -> None:
    raise SystemExit(128 + signum)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rtf', type=float, default=0.05, help='real-time factor of the paced sim')
    ap.add_argument('--stop', type=float, default=2.5, help='sim seconds flown per run')
    ap.add_argument('--out', type=Path, default=Path('out/link'))
    ap.add_argument('--l1', action='store_true', help='run l1_node too (σ̂ recorded)')
    ap.add_argument('--quick', action='store_true', help='0 and 20 ms only')
    ap.add_argument('--domain', type=int, default=77, help='ROS_DOMAIN_ID of the runs')
    args = ap.parse_args(argv)
    # SIGTERM (and SIGINT, ignored in a background job) end the study through its clean-ups
    signal.signal(signal.SIGTERM, _exit_cleanly)
    signal.signal(signal.SIGINT, _exit_cleanly)
    why = netns.unavailable_reason()
    if why is not None:
        print(f'bench_link: cannot make test hosts here: {why}')
        return 1
    netem = netns.netem_unavailable_reason()
    print(f'link emulation: user-space relay (tc netem unavailable: {netem})' if netem else
          'link emulation: user-space relay (netem present; the relay keeps runs comparable)')
    flight = SplitFlight(feedforward='static', l1=args.l1, mission='flight_test',
                         payload_kg=0.0, duration_s=4.0, stop_s=args.stop,
                         real_time_factor=args.rtf)
    print(f'flight: {flight.name}, mission {flight.mission}, {args.stop} s at r = {args.rtf}; '
          f'sim radio latency {sim_radio_latency_s() * 1e3:.1f} ms one way', flush=True)
    delays = (0.0, 20.0) if args.quick else DELAYS_MS
    points = [(d, 0.0, 0.0) for d in delays] + [RADIO_CASE]
    t0 = time.perf_counter()
    rows = study(flight, out=args.out, points=points, domain_id=args.domain)
    (args.out / 'degradation.json').write_text(json.dumps(rows, indent=1, default=str))
    figure(rows, args.out / 'degradation.png')
    print(f'wrote {args.out / "degradation.png"} and degradation.json '
          f'({time.perf_counter() - t0:.0f} s)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
