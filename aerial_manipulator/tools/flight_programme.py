"""The main job's flight programme: chapter 5 flown over the ROS 2 graph, segment by segment.

For each segment of :func:`aerial_manipulator.sim.programme.programme` — take-off, the six
5.2 trials, the 5.1.3 L1 pick-up, landing — it starts the graph in lockstep
(:func:`aerial_manipulator.harness.graph_run.fly`: ``sim_node`` flying the segment's mission,
``feedforward_node`` with the trial's mode, modelled payload and gravity form, ``l1_node``
for the L1 trial), records it to a bag, and prints one progress line beside the same
scenario flown headless (:func:`aerial_manipulator.sim.scenarios.run_scenario`, the
reference the chapter-5 tests assert). The headless references and the figures are made in
one worker process while the graph flies: they need nothing of the graph but its
trajectory, and the graph's lockstep leaves a core partly idle. Then it writes
``OUT/programme.md`` (the metrics table, ROS and headless side by side, and the take-off /
landing checks) and one three-panel figure per segment, ``OUT/<mission>.png``, in the
thesis' panel order: manipulator command, pitch response, translation response.
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable

import numpy as np

from aerial_manipulator.sim import programme as pg
from aerial_manipulator.sim.scenarios import markdown_table, metrics, run_scenario


@dataclasses.dataclass
class SegmentResult:
    """One flown segment: ROS and headless trajectories, wall seconds, bag directory."""

    segment: pg.Segment
    ros: object
    headless: object
    wall_s: float   # the graph run's
    bag_dir: Path | None
    figure: object = None   # the figure being drawn by the pool (a Future of figure_job)


def fly_programme(args, ctx, progress: Callable[[str], None], pool=None) -> list[SegmentResult]:
    """Fly every segment, or those of ``args.segments`` (``args``: out, seed, composed, no_bag,
    segments: a tuple of mission names or None for all); ``ctx`` an rclpy Context.

    The headless references are flown by ``pool`` (a ``concurrent.futures`` executor, e.g.
    :func:`reference_pool`'s worker process) while the graph flies, all submitted first and
    collected segment by segment, and each segment's figure is drawn there as soon as both
    runs are in (``SegmentResult.figure``); without a pool, references here after each
    graph run and no figures."""
    from aerial_manipulator.harness.graph_run import Configuration, fly
    segs = _segments(args)
    refs = {seg.mission: pool.submit(headless_reference, seg.mission, args.seed)
            for seg in segs} if pool is not None else {}
    out = []
    for i, seg in enumerate(segs, 1):
        sc = dataclasses.replace(seg.scenario, seed=args.seed)
        t0 = time.perf_counter()
        r = fly(Configuration.of(sc), context=ctx, out_dir=args.out / seg.mission,
                duration_s=sc.duration_s, seed=args.seed, payload_kg=sc.payload_kg,
                composed=args.composed, bag=not args.no_bag, mission=seg.mission,
                control_rate_hz=seg.control_rate_hz, stop_on_crash=False)
        t1 = time.perf_counter()
        ref, ref_s = (refs[seg.mission].result() if refs
                      else headless_reference(seg.mission, args.seed))
        res = SegmentResult(seg, r.trajectory, ref, t1 - t0, r.bag_dir)
        waited = time.perf_counter() - t1
        if pool is not None:
            res.figure = pool.submit(figure_job, seg.mission, res.ros, ref,
                                     args.out / f'{seg.mission}.png')
        progress(f'[{i}/{len(segs)}] {seg.mission:9s} {sc.name}: {r.sim_s:.1f} s of sim time '
                 f'in {res.wall_s:.1f} s (headless {ref_s:.1f} s'
                 + (f', waited {waited:.1f} s' if refs else '') + f'); {_summary(res)}')
        out.append(res)
    return out


def _segments(args) -> list[pg.Segment]:
    segs = pg.programme(_landed_z())
    if getattr(args, 'segments', None):
        segs = [seg for seg in segs if seg.mission in args.segments]
    return segs


def headless_reference(mission: str, seed: int) -> tuple[object, float]:
    """The programme segment ``mission`` flown headless with seed ``seed``: its Trajectory
    and the wall seconds it took (picklable arguments: a worker process can run it)."""
    from aerial_manipulator.sim.config import load_sim_config
    from aerial_manipulator.vehicle_config import load_vehicle_config
    t0 = time.perf_counter()
    sc = dataclasses.replace(pg.programme_scenario(mission, _landed_z()), seed=seed)
    return run_scenario(load_vehicle_config(), load_sim_config(), sc), time.perf_counter() - t0


def reference_pool():
    """One worker process (spawned: this process has rclpy and DDS threads running) for the
    headless references and the figures, beside the graph's own processes."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    return ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context('spawn'))


def _summary(res: SegmentResult) -> str:
    sc = res.segment.scenario
    if sc.start_landed:
        m = pg.takeoff_metrics(res.ros)
        return f'hover in {m["time_to_hover_s"]:.2f} s, overshoot {m["overshoot_m"]:.3f} m'
    if sc.disarm_on_touchdown:
        m = pg.landing_metrics(res.ros, _landed_z())
        return (f'touchdown {m["touchdown_speed_m_s"]:.2f} m/s, disarmed '
                f'{m["disarm_delay_s"]:.2f} s after')
    m, h = metrics(res.ros), metrics(res.headless)
    return (f'peak pos err {m["peak_position_error_m"]:.3f} m (headless '
            f'{h["peak_position_error_m"]:.3f}), RMS pitch err {m["rms_pitch_error_deg"]:.2f}° '
            f'({h["rms_pitch_error_deg"]:.2f}°)' + (' LOST CONTROL' if m['lost'] else ''))


def _landed_z() -> float:
    from aerial_manipulator.sim.config import load_sim_config
    return load_sim_config().physics.landing_gear_height_m


def report(results: list[SegmentResult]) -> str:
    """The programme's Markdown report: trial metrics (ROS, headless) and ground checks."""
    air = [r for r in results if not (r.segment.scenario.start_landed
                                      or r.segment.scenario.disarm_on_touchdown)]
    ros = markdown_table([(f'{r.segment.mission}: {r.segment.scenario.name}', metrics(r.ros))
                          for r in air])
    ref = markdown_table([(f'{r.segment.mission}: {r.segment.scenario.name}',
                           metrics(r.headless)) for r in air])
    lines = ['| segment | run | check | measured |', '|---|---|---|---:|']
    for r in results:
        sc = r.segment.scenario
        for run, tr in (('ROS', r.ros), ('headless', r.headless)):
            if sc.start_landed:
                m = pg.takeoff_metrics(tr)
                lines += [f'| take-off | {run} | time to hover ±5 cm (s) | '
                          f'{m["time_to_hover_s"]:.2f} |',
                          f'| take-off | {run} | overshoot above 1 m (m) | {m["overshoot_m"]:.3f} |']
            elif sc.disarm_on_touchdown:
                m = pg.landing_metrics(tr, _landed_z())
                lines += [f'| landing | {run} | touchdown speed (m/s) | '
                          f'{m["touchdown_speed_m_s"]:.3f} |',
                          f'| landing | {run} | disarmed after touchdown (s) | '
                          f'{m["disarm_delay_s"]:.2f} |']
    return ('## Flight programme over ROS 2 (lockstep)\n\n' + ros
            + '\n## The same scenarios headless (in-process graph)\n\n' + ref
            + '\n## Take-off and landing\n\n' + '\n'.join(lines) + '\n')


def write_figure(res: SegmentResult, path: Path) -> None:
    """The thesis' three panels for one segment: manipulator command, pitch, translation."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    tr, ref = res.ros, res.headless
    fig, ax = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True)
    ax[0].plot(tr.t, np.degrees(tr.arm_command[:, 0]), 'k--', label='command (both links)')
    ax[0].plot(tr.t, np.degrees(tr.arm_angles[:, 0]), label='link 1')
    ax[0].plot(tr.t, np.degrees(tr.arm_angles[:, 1]), label='link 2')
    ax[0].set(ylabel='body-relative angle (deg)', title='manipulator command')
    ax[1].plot(tr.t, np.degrees(tr.rpy_ref[:, 1]), 'k--', label='θ_d (reference)')
    ax[1].plot(tr.t, np.degrees(tr.rpy[:, 1]), label='θ, ROS graph')
    ax[1].plot(ref.t, np.degrees(ref.rpy[:, 1]), ':', color='0.4', label='θ, headless')
    ax[1].set(ylabel='pitch (deg)', title='pitch response')
    sc = res.segment.scenario
    if sc.start_landed or sc.disarm_on_touchdown:
        _height_panel(ax[2], tr, ref)
    else:
        for i, axis in enumerate('xyz'):
            ax[2].plot(tr.t, tr.position[:, i] - tr.position_ref[:, i], label=f'{axis} error')
        big = int(np.argmax(np.max(np.abs(ref.position - ref.position_ref), axis=0)))
        ax[2].plot(ref.t, ref.position[:, big] - ref.position_ref[:, big], ':', color='0.4',
                   label=f'{"xyz"[big]} error, headless')
        ax[2].set(ylabel='position error (m)', title='translation response (truth − setpoint)')
    ax[2].set(xlabel='time (s)')
    for a in ax:
        a.grid(True)
        a.legend(fontsize=8, loc='best')
    fig.suptitle(f'{res.segment.mission}: {res.segment.scenario.name}')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _height_panel(ax, tr, ref) -> None:
    """Take-off / landing: height against its setpoint, and where the motors were on."""
    ax.plot(tr.t, tr.position_ref[:, 2], 'k--', label='z setpoint')
    ax.plot(tr.t, tr.position[:, 2], label='z, ROS graph')
    ax.plot(ref.t, ref.position[:, 2], ':', color='0.4', label='z, headless')
    if tr.motors_on is not None:
        ax.fill_between(tr.t, 0.0, 1.1, where=~tr.motors_on, color='0.85',
                        label='motors off (ROS)')
    ax.set(ylabel='height (m)', title='translation response (height)')


def figure_job(mission: str, ros, headless, path: Path) -> float:
    """:func:`write_figure` for segment ``mission`` (picklable arguments, for the worker);
    returns its wall seconds."""
    t0 = time.perf_counter()
    seg = {s.mission: s for s in pg.programme(_landed_z())}[mission]
    write_figure(SegmentResult(seg, ros, headless, 0.0, None), path)
    return time.perf_counter() - t0


def run(args, ctx, progress: Callable[[str], None]) -> int:
    """Fly the programme, write the report and figures; 0 unless a trial lost control.
    The headless references and the figures are made in a worker process while the graph
    flies (:func:`reference_pool`)."""
    with reference_pool() as pool:
        results = fly_programme(args, ctx, progress, pool)
        t0 = time.perf_counter()
        text = report(results)
        (args.out / 'programme.md').write_text(text)
        drawn = sum(r.figure.result() for r in results)
    progress(f'figures: {drawn:.1f} s of drawing in the worker, '
             f'{time.perf_counter() - t0:.1f} s waited for them at the end')
    progress('\n' + text)
    lost = [r.segment.mission for r in results
            if not r.segment.scenario.start_landed and not r.segment.scenario.disarm_on_touchdown
            and metrics(r.ros)['lost']]
    if lost:
        progress(f'lost control in: {", ".join(lost)}')
    progress(f'wrote {args.out / "programme.md"}, {len(results)} figures '
             f'{args.out}/<segment>.png' + ('' if args.no_bag else f', bags {args.out}/*/bag'))
    return 1 if lost else 0
