"""Benchmark: real-time factor of the simulated vehicle at 1 kHz physics.

    python -m aerial_manipulator.bench.sim [--seconds N] [--profile]

Measures, in the same run: (1) bare ``mj_step`` on the same model (the floor); (2) the plant
alone (rotor lag + servo law + ``mj_step``); (3) the full :class:`Simulator` (plant, firmware
at 500/100 Hz, IMU, Vicon, radio queues, 100 Hz logs) hovering with the arm swinging and
setpoints at 100 Hz; (4) the same plus the in-process graph (feedforward + angular
acceleration + L1). For each it prints the median and p99 wall time per simulated second,
the real-time factor (simulated / wall) and the ratio against bare ``mj_step``; then the same
on this thread's CPU time (``time.thread_time``), which a loaded, shared machine inflates far
less than wall time (the load average is printed before and after). ``--profile`` prints the
top functions of (3) by own CPU time (cProfile).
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

from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.graph import InProcessGraph
from aerial_manipulator.sim.physics import Plant
from aerial_manipulator.sim.simulator import Simulator
from aerial_manipulator.vehicle_config import load_vehicle_config

STEPS_PER_S = 1000
TARGET_RT = 100.0   # target real-time factor of the simulator layer (3)


def _bare(plant: Plant):
    m, d = plant.model, plant.data

    def one_second() -> None:
        for _ in range(STEPS_PER_S):
            mujoco.mj_step(m, d)
    return one_second


def _plant(plant: Plant):
    def one_second() -> None:
        for _ in range(STEPS_PER_S):
            plant.step()
    return one_second


def _simulator(sim: Simulator, graph: InProcessGraph | None):
    def one_second() -> None:
        for _ in range(100):
            t = sim.time_s
            a = 0.8 * math.sin(2.0 * t)
            sim.set_arm_command((a, a), t)
            sim.set_position_setpoint((0.0, 0.0, 1.0), 0.0, t)
            for _ in range(5):
                out = sim.step(2)
                if graph is not None:
                    graph.process(sim, out, (a, a))
    return one_second


def _measure(fn, seconds: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall and CPU seconds of each of ``seconds`` calls of ``fn`` (after one warm-up)."""
    fn()  # warm-up
    walls, cpus = [], []
    for _ in range(seconds):
        c0, t0 = time.thread_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.thread_time() - c0)
    return np.array(walls), np.array(cpus)


def _load() -> str:
    try:
        with open('/proc/loadavg', encoding='ascii') as f:
            return ' '.join(f.read().split()[:3])
    except OSError:
        return 'n/a'


def main(argv: list[str] | None = None) -> int:
    """Console entry point (see the module docstring)."""
    p = argparse.ArgumentParser(prog='bench_sim', description=__doc__.split('\n')[0])
    p.add_argument('--seconds', type=int, default=10, help='simulated seconds per case')
    p.add_argument('--profile', action='store_true')
    args = p.parse_args(argv)
    vcfg, scfg = load_vehicle_config(), load_sim_config()
    sim = Simulator(vcfg, scfg, seed=0)
    sim.reset(airborne=True)
    graph = InProcessGraph(vcfg, feedforward='full', l1=True)
    graph.reset()
    sim_g = Simulator(vcfg, scfg, seed=0)
    sim_g.reset(airborne=True)
    hover = Plant(vcfg, scfg)
    hover.reset(position=(0.0, 0.0, 1.0))
    bare = Plant(vcfg, scfg)
    bare.reset(position=(0.0, 0.0, 1.0))
    cases = (('bare mj_step', _bare(bare)), ('plant', _plant(hover)),
             ('simulator (firmware+sensors)', _simulator(sim, None)),
             ('simulator + in-process graph', _simulator(sim_g, graph)))
    print(f'load average {_load()}; {args.seconds} simulated s per case, 1 kHz physics')
    head = (f'{"case":32s} {"median s/sim-s":>15s} {"p99":>9s} {"RT factor":>10s} '
            f'{"x bare":>7s} | {"cpu s/sim-s":>12s} {"cpu p99":>8s} {"cpu RT":>7s} {"x bare":>7s}')
    print(head)
    base, rt = None, {}
    for name, fn in cases:
        wall, cpu = _measure(fn, args.seconds)
        med, p99 = float(np.median(wall)), float(np.percentile(wall, 99))
        cmed, cp99 = float(np.median(cpu)), float(np.percentile(cpu, 99))
        base = (med, cmed) if base is None else base
        print(f'{name:32s} {med:15.4f} {p99:9.4f} {1.0 / med:10.1f} {med / base[0]:7.2f} | '
              f'{cmed:12.4f} {cp99:8.4f} {1.0 / cmed:7.1f} {cmed / base[1]:7.2f}')
        rt[name] = (1.0 / med, 1.0 / cmed)
    wall_rt, cpu_rt = rt[cases[2][0]]
    print(f'target >= {TARGET_RT:.0f}x real time with firmware and sensors: '
          f'{wall_rt:.1f}x wall, {cpu_rt:.1f}x CPU ({"met" if wall_rt >= TARGET_RT else "missed"})')
    print(f'load average {_load()}')
    if args.profile:
        prof = cProfile.Profile(time.thread_time)
        prof.runcall(_simulator(sim, None))
        pstats.Stats(prof, stream=sys.stdout).sort_stats('tottime').print_stats(15)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
