"""``bag_figures``: the thesis' chapter-5 panels from one or several bags, runs overlaid.

    bag_figures BAG [BAG ...] -o OUT.png [--label LABEL ...] [--namespace NS]
                [--ros-args -r __ns:=NS]

One PNG, four panels, one colour per run (label: ``--label`` per bag, else the bag
directory's name, e.g. baseline / static / full / + L1), each run's time from its own
first sample:

1. manipulator command (figs. 5.4, 5.7, ...): ``arm/command`` joint angles (solid), and the
   measured (``sim/arm_joint_states``) or estimated (``arm/joint_states``) angles (dotted), deg;
2. pitch response (5.5, 5.8, ...): pitch θ (ZYX, > 0 nose down) from ``sim/ground_truth``,
   else the ``imu`` attitude (solid), vs ``control/attitude_reference`` (dashed), deg;
3. translation response (5.6, 5.9, ...): x and z from ``sim/ground_truth``, else ``odom``
   (solid: x, dash-dot: z), vs ``cmd/pose`` (dashed), m;
4. control signals (5.2b): pitch torque of ``control/moment`` (solid), ``control/feedforward``
   (dashed) and ``control/l1`` (dotted), N·m.
"""
from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from aerial_manipulator.bag.cli_args import split_ros_args
from aerial_manipulator.bag.errors import BagError
from aerial_manipulator.bag.reader import read_topics, stamps_ns, to_array
from aerial_manipulator.model.rotation import quat_to_euler_zyx

PROG = 'bag_figures'
TOPICS = ('arm/command', 'sim/arm_joint_states', 'arm/joint_states', 'sim/ground_truth',
          'imu', 'odom', 'control/attitude_reference', 'cmd/pose', 'control/moment',
          'control/feedforward', 'control/l1')
PANELS = ('manipulator command', 'pitch response', 'translation response', 'control signals')


def _series(samples, path: str, t0_ns: int, column=None, scale: float = 1.0):
    """(t_s from t0, values) of field ``path`` (column of a vector), or None when empty."""
    if not samples:
        return None
    t = (stamps_ns(samples) - t0_ns) * 1e-9
    values = to_array(samples, path)[1]
    if column is not None:
        values = values[:, column]
    return t, values * scale


def _pitch(samples, path: str, t0_ns: int):
    if not samples:
        return None
    t = (stamps_ns(samples) - t0_ns) * 1e-9
    q = to_array(samples, path)[1]
    return t, np.degrees([quat_to_euler_zyx(qi)[1] for qi in q])


def _joint_angles(samples, t0_ns: int):
    """JointState positions in deg, (t, (N, 2)); names in message order (joint1, joint2)."""
    if not samples:
        return None
    t = (stamps_ns(samples) - t0_ns) * 1e-9
    pos = np.array([list(m.position)[:2] for _, m in samples], dtype=float)
    return t, np.degrees(pos)


def _first_stamp(data: dict) -> int:
    firsts = [int(stamps_ns(v)[0]) for v in data.values() if v]
    if not firsts:
        raise BagError('none of the plotted topics is in the bag: ' + ', '.join(TOPICS))
    return min(firsts)


def _run_series(data: dict, t0: int) -> dict[str, list[tuple[str, tuple]]]:
    """Per panel: (line style, (t, y)) pairs for one run; y may have 1 or 2 columns."""
    truth = data['sim/ground_truth']
    measured = data['sim/arm_joint_states'] or data['arm/joint_states']
    pose = truth or data['odom']
    return {
        PANELS[0]: [('-', _joint_angles(data['arm/command'], t0)),
                    (':', _joint_angles(measured, t0))],
        PANELS[1]: [('-', _pitch(truth, 'pose.pose.orientation', t0) if truth
                     else _pitch(data['imu'], 'orientation', t0)),
                    ('--', _series(data['control/attitude_reference'], 'vector', t0, 1,
                                   180.0 / np.pi))],
        PANELS[2]: [('-', _series(pose, 'pose.pose.position', t0, 0)),
                    ('-.', _series(pose, 'pose.pose.position', t0, 2)),
                    ('--', _series(data['cmd/pose'], 'pose.position', t0, 0)),
                    ('--', _series(data['cmd/pose'], 'pose.position', t0, 2))],
        PANELS[3]: [('-', _series(data['control/moment'], 'wrench.torque', t0, 1)),
                    ('--', _series(data['control/feedforward'], 'wrench.torque', t0, 1)),
                    (':', _series(data['control/l1'], 'wrench.torque', t0, 1))],
    }


_YLABEL = {PANELS[0]: 'joint angle [deg]', PANELS[1]: 'pitch θ [deg]',
           PANELS[2]: 'position x, z [m]', PANELS[3]: 'pitch torque [N·m]'}
_LEGEND = {PANELS[0]: 'solid: arm/command, dotted: joint states',
           PANELS[1]: 'solid: pitch, dashed: reference',
           PANELS[2]: 'solid: x, dash-dot: z, dashed: cmd/pose',
           PANELS[3]: 'solid: moment, dashed: feedforward, dotted: L1'}


def plot_runs(bag_paths: Sequence[str | os.PathLike], labels: Sequence[str] | None,
              out_png: str | os.PathLike, namespace: str = '') -> dict[str, dict[str, int]]:
    """Draw the four panels for ``bag_paths`` into ``out_png``.

    Returns ``{panel: {label: samples drawn}}`` (0 where a run has no data for a panel).
    Raises :class:`BagError` for an unreadable bag or mismatched labels.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    paths = [Path(p) for p in bag_paths]
    if not paths:
        raise BagError('no bag given')
    labels = list(labels) if labels else [p.resolve().name for p in paths]
    if len(labels) != len(paths):
        raise BagError(f'{len(labels)} labels for {len(paths)} bags')
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(9, 11), sharex=True)
    drawn = {panel: {} for panel in PANELS}
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for k, (path, label) in enumerate(zip(paths, labels)):
        data = read_topics(path, TOPICS, namespace=namespace)
        series = _run_series(data, _first_stamp(data))
        color = colors[k % len(colors)]
        for ax, panel in zip(axes, PANELS):
            drawn[panel][label] = _draw(ax, series[panel], color, label)
    for ax, panel in zip(axes, PANELS):
        ax.set_title(f'{panel}  ({_LEGEND[panel]})', fontsize=9)
        ax.set_ylabel(_YLABEL[panel])
        ax.grid(True, alpha=0.3)
        if any(drawn[panel].values()):
            ax.legend(fontsize=8, loc='best')
        else:
            ax.text(0.5, 0.5, 'no data', transform=ax.transAxes, ha='center')
    axes[-1].set_xlabel('time [s]')
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return drawn


def _draw(ax, lines, color: str, label: str) -> int:
    count, labelled = 0, False
    for style, series in lines:
        if series is None:
            continue
        t, y = series
        y = y.reshape(len(t), -1)
        for col in range(y.shape[1]):
            ax.plot(t, y[:, col], style, color=color, linewidth=1.0,
                    alpha=1.0 if col == 0 else 0.6, label=None if labelled else label)
            labelled = True
        count += len(t)
    return count


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``bag_figures``; returns the process exit code."""
    p = argparse.ArgumentParser(prog=PROG, description='Chapter-5 panels from bags, overlaid.')
    p.add_argument('bags', nargs='+', metavar='BAG')
    p.add_argument('-o', '--output', required=True, metavar='OUT.png')
    p.add_argument('--label', action='append', default=None,
                   help='label of each bag, in order (default: the directory names)')
    p.add_argument('--namespace', default='', help='vehicle namespace, e.g. /cf1')
    own, ros_namespace = split_ros_args(sys.argv if argv is None else argv)
    opts = p.parse_args(own)
    opts.namespace = opts.namespace or ros_namespace
    try:
        drawn = plot_runs(opts.bags, opts.label, opts.output, namespace=opts.namespace)
    except (BagError, OSError) as exc:
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return 1
    for panel, runs in drawn.items():
        print(f'{panel}: ' + ', '.join(f'{k} {n}' for k, n in runs.items()))
    print(f'{PROG}: wrote {opts.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
