"""Benchmark: the simulator's cost against MuJoCo's own, as ratios measured in one run.

    python -m aerial_manipulator.bench.sim [--seconds N] [--no-accuracy] [--profile]

Cases, each one simulated second per round, the rounds interleaved (so the machine's load
drifts over all cases alike): bare ``mj_step`` of the model with each MuJoCo integrator at
1 ms (:data:`~aerial_manipulator.sim.accuracy.CANDIDATES`); the plant with the committed
settings (rotor lag + servo law + ``mj_step``); the :class:`Simulator` (plant, firmware at
500/100 Hz, IMU, Vicon, radio queues, 100 Hz logs) hovering with the arm swinging and
setpoints at 100 Hz; the same flight in the compiled vehicle loop
(:class:`~aerial_manipulator.sim.compiled.CompiledSimulator`); the Python one plus the
in-process graph (feedforward + angular acceleration + L1). Times are this thread's CPU
time (``time.thread_time``; a loaded, shared machine inflates it far less than wall time),
wall time beside it; median and p99 per simulated second.

Printed ratios (medians of CPU time):

* simulator (firmware + sensors) / bare ``mj_step`` of the same model, for the Python loop
  and for the compiled loop — target ≤ 1.5;
* bare ``mj_step`` of the committed setting / that of the fastest setting passing the
  accuracy test (:mod:`aerial_manipulator.sim.accuracy`, run here unless ``--no-accuracy``)
  — target ≤ 2;
* the in-process graph's share of the simulator-with-graph time;
* absolute real-time factors, with the load average before and after.

``--profile`` prints the top functions of the simulator case by own CPU time (cProfile,
over ``--seconds`` simulated seconds of a fresh simulator).
"""
from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import sys
import time

import mujoco
import numpy as np

from aerial_manipulator.sim import accuracy
from aerial_manipulator.sim.compiled import CompiledSimulator
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.graph import InProcessGraph
from aerial_manipulator.sim.physics import Plant
from aerial_manipulator.sim.simulator import Simulator
from aerial_manipulator.vehicle_config import load_vehicle_config, merge

SIM_RATIO_TARGET = 1.5      # simulator / bare mj_step of the same model
STEP_RATIO_TARGET = 2.0     # committed bare step / fastest passing setting's bare step
COMPILED = 'simulator, compiled loop'


def _bare(plant: Plant):
    m, d = plant.model, plant.data
    steps = round(1.0 / plant.dt)

    def one_second() -> None:
        for _ in range(steps):
            mujoco.mj_step(m, d)
    return one_second


def _plant(plant: Plant):
    steps = round(1.0 / plant.dt)

    def one_second() -> None:
        for _ in range(steps):
            plant.step()
    return one_second


def _simulator(sim: Simulator, graph: InProcessGraph | None):
    sub = round(0.002 / sim.dt)

    def one_second() -> None:
        for _ in range(100):
            t = sim.time_s
            a = 0.8 * math.sin(2.0 * t)
            sim.set_arm_command((a, a), t)
            sim.set_position_setpoint((0.0, 0.0, 1.0), 0.0, t)
            for _ in range(5):
                out = sim.step(sub)
                if graph is not None:
                    graph.process(sim, out, (a, a))
    return one_second


def _hovering_plant(vcfg, scfg) -> Plant:
    p = Plant(vcfg, scfg)
    p.reset(position=(0.0, 0.0, 1.0))
    w = math.sqrt(vcfg.total_mass_kg * 9.80665 / 4.0
                  / vcfg.quadrotor.thrust_coefficient_n_per_rad2_s2)
    p.rotor_speed[:] = [w] * 4
    p.set_rotor_commands([w * w] * 4)
    p.step()
    return p


def _with(scfg, integrator: str, timestep_s: float):
    from aerial_manipulator.sim.config import sim_config_from_mapping
    from aerial_manipulator.sim.scenarios import _as_mapping
    return sim_config_from_mapping(merge(_as_mapping(scfg), {'physics': {
        'integrator': integrator, 'timestep_s': timestep_s}}))


def _cases(vcfg, scfg) -> dict:
    cases = {f'bare mj_step {n} {dt * 1e3:g} ms': _bare(_hovering_plant(vcfg, _with(scfg, n, dt)))
             for n, dt in accuracy.CANDIDATES}
    cases['bare mj_step (committed)'] = _bare(_hovering_plant(vcfg, scfg))
    cases['plant'] = _plant(_hovering_plant(vcfg, scfg))
    sim = Simulator(vcfg, scfg, seed=0)
    sim.reset(airborne=True)
    cases['simulator (firmware+sensors)'] = _simulator(sim, None)
    sim_c = CompiledSimulator(vcfg, scfg, seed=0)
    sim_c.reset(airborne=True)
    cases[COMPILED] = _simulator(sim_c, None)
    sim_g = Simulator(vcfg, scfg, seed=0)
    sim_g.reset(airborne=True)
    graph = InProcessGraph(vcfg, feedforward='full', l1=True)
    graph.reset()
    cases['simulator + in-process graph'] = _simulator(sim_g, graph)
    return cases


def _measure(cases: dict, rounds: int) -> dict:
    """CPU and wall seconds of each case's one simulated second, ``rounds`` interleaved rounds
    after one warm-up round."""
    for fn in cases.values():
        fn()
    out = {name: ([], []) for name in cases}
    for _ in range(rounds):
        for name, fn in cases.items():
            c0, t0 = time.thread_time(), time.perf_counter()
            fn()
            out[name][0].append(time.thread_time() - c0)
            out[name][1].append(time.perf_counter() - t0)
    return {k: (np.array(c), np.array(w)) for k, (c, w) in out.items()}


def _load() -> str:
    try:
        with open('/proc/loadavg', encoding='ascii') as f:
            return ' '.join(f.read().split()[:3])
    except OSError:
        return 'n/a'


def _passing(vcfg, scfg) -> dict:
    """Candidate name -> (passes, worst fraction of its tolerance) by the accuracy test."""
    cache: dict = {}
    out = {}
    for n, dt in accuracy.CANDIDATES:
        checks = accuracy.accuracy_checks(vcfg, scfg, n, dt, reference_cache=cache)
        out[f'bare mj_step {n} {dt * 1e3:g} ms'] = (all(c.ok for c in checks),
                                                    accuracy.worst_fraction(checks))
    return out


def _table(res: dict, passing: dict) -> None:
    print(f'{"case":34s} {"cpu s/sim-s":>11s} {"p99":>8s} {"RT x":>7s} | '
          f'{"wall s/sim-s":>12s} {"p99":>8s} {"RT x":>7s} | accuracy (worst/allowed)')
    for name, (cpu, wall) in res.items():
        cm, cp, wm, wp = (float(np.median(cpu)), float(np.percentile(cpu, 99)),
                          float(np.median(wall)), float(np.percentile(wall, 99)))
        acc = ''
        if name in passing:
            ok, worst = passing[name]
            acc = f'{"pass" if ok else "FAIL"} ({worst:.3g})'
        print(f'{name:34s} {cm:11.4f} {cp:8.4f} {1 / cm:7.1f} | {wm:12.4f} {wp:8.4f} '
              f'{1 / wm:7.1f} | {acc}')


def _ratios(res: dict, passing: dict, committed: str) -> None:
    med = {k: float(np.median(c)) for k, (c, _w) in res.items()}
    bare, sim, simg = (med['bare mj_step (committed)'], med['simulator (firmware+sensors)'],
                       med['simulator + in-process graph'])
    r1 = sim / bare
    print(f'simulator (firmware+sensors) / bare mj_step: {r1:.2f}  '
          f'(target <= {SIM_RATIO_TARGET}: {"met" if r1 <= SIM_RATIO_TARGET else "missed"})')
    rc = med[COMPILED] / bare
    print(f'{COMPILED} / bare mj_step: {rc:.2f}  '
          f'(target <= {SIM_RATIO_TARGET}: {"met" if rc <= SIM_RATIO_TARGET else "missed"})')
    ok = [k for k, (p, _w) in passing.items() if p]
    if ok:
        fastest = min(ok, key=med.get)
        r2 = bare / med[fastest]
        print(f'bare mj_step ({committed}) / fastest passing ({fastest[13:]}): {r2:.2f}  '
              f'(target <= {STEP_RATIO_TARGET}: '
              f'{"met" if r2 <= STEP_RATIO_TARGET else "missed"})')
    elif passing:
        print('no candidate setting passed the accuracy test')
    print(f'in-process graph share of simulator + graph: {(simg - sim) / simg:.0%} '
          f'({(simg - sim) * 1e3:.2f} ms CPU per sim-s)')
    print(f'real-time factors (CPU): bare {1 / bare:.0f}x, plant {1 / med["plant"]:.0f}x, '
          f'simulator {1 / sim:.0f}x, compiled {1 / med[COMPILED]:.0f}x, '
          f'with graph {1 / simg:.0f}x')


def main(argv: list[str] | None = None) -> int:
    """Console entry point (see the module docstring)."""
    p = argparse.ArgumentParser(prog='bench_sim', description=__doc__.split('\n')[0])
    p.add_argument('--seconds', type=int, default=10, help='simulated seconds (rounds) per case')
    p.add_argument('--no-accuracy', action='store_true',
                   help='skip the accuracy test of the candidate settings (~20 flights)')
    p.add_argument('--profile', action='store_true')
    args = p.parse_args(argv)
    if args.seconds < 1:
        p.error(f'--seconds must be >= 1, got {args.seconds}')
    vcfg, scfg = load_vehicle_config(), load_sim_config()
    ph = scfg.physics
    committed = f'{ph.integrator} {ph.timestep_s * 1e3:g} ms'
    print(f'load average {_load()}; committed physics {committed}; '
          f'{args.seconds} rounds of one simulated s per case')
    passing = {} if args.no_accuracy else _passing(vcfg, scfg)
    cases = _cases(vcfg, scfg)
    res = _measure(cases, args.seconds)
    _table(res, passing)
    _ratios(res, passing, committed)
    print(f'load average {_load()}')
    if args.profile:
        sim = Simulator(vcfg, scfg, seed=0)
        sim.reset(airborne=True)
        one_second = _simulator(sim, None)
        prof = cProfile.Profile(time.thread_time)
        for _ in range(args.seconds):
            prof.runcall(one_second)
        pstats.Stats(prof, stream=sys.stdout).sort_stats('tottime').print_stats(15)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
