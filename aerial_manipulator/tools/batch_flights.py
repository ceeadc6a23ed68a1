"""``batch_flights``: many simulated flights across cores, resumable, as one table + figures.

    batch_flights envelope [--out DIR] [--engine serial|processes|dask] [--workers N]
                           [--address tcp://HOST:8786] [--payloads-g G,G,...]
                           [--swings-s S,S,...] [--configs NAME,...] [--seed N]
                           [--firmware-impl python|c|compiled] [--quiet]

``envelope`` flies the flight-envelope map of :mod:`aerial_manipulator.sim.envelope`:
payload mass × arm swing time × configuration. Writes to ``--out`` (default
``out/envelope/``): ``flights.csv`` (the journal: one row per finished flight; re-running
the same command after a kill flies only what is missing, see
:mod:`aerial_manipulator.sim.batch`), ``table.csv`` (the rows sorted by id),
``envelope.png`` (heat maps of peak pitch error and peak position error per configuration,
lost-control cells grey and marked ✕, fig. 4.4's limit at full reach dashed, the thesis'
25 g / 1 s case ringed) and ``summary.md``. The progress bar goes to stderr. ``--engine dask`` with
``--address`` runs the same tasks on an existing Dask cluster; without it, on a local one.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from aerial_manipulator.errors import AerialManipulatorError
from aerial_manipulator.sim import batch, envelope
from aerial_manipulator.sim.compiled import IMPLS

DEFAULT_PAYLOADS_G = (0.0, 25.0, 50.0, 75.0, 100.0, 125.0)
DEFAULT_SWINGS_S = (0.3, 0.6, 1.0, 2.0, 3.0)
THESIS_CASE = (0.025, 1.0)    # [thesis] 25 g through the 1 s swing (fig. 5.3 b)


def _floats(text: str, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(',') if x.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f'{what}: expected comma-separated numbers, '
                                         f'got {text!r}') from exc
    if not vals or any(not np.isfinite(v) or v < 0.0 for v in vals):
        raise argparse.ArgumentTypeError(f'{what}: expected finite numbers >= 0, got {text!r}')
    return vals


def grid(rows: list[dict], key: str, payloads, swings, config: str) -> np.ndarray:
    """(payload, swing) array of ``key`` for one configuration (NaN where no row)."""
    out = np.full((len(payloads), len(swings)), np.nan)
    pi = {p: i for i, p in enumerate(payloads)}
    si = {s: j for j, s in enumerate(swings)}
    for r in rows:
        if r['config'] == config and r['payload_kg'] in pi and r['swing_s'] in si:
            out[pi[r['payload_kg']], si[r['swing_s']]] = float(r[key])
    return out


def plot_envelope(rows, payloads, swings, configs, limit_kg: float, path: Path) -> Path:
    """Heat maps (rows: peak pitch error, peak position error; columns: configurations)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    keys = (('peak_pitch_error_deg', 'peak pitch error (deg)'),
            ('peak_position_error_m', 'peak position error (m)'))
    fig, axes = plt.subplots(2, len(configs), figsize=(4.2 * len(configs), 7.0), squeeze=False)
    for r, (key, label) in enumerate(keys):
        losts = [grid(rows, 'lost', payloads, swings, c) for c in configs]
        vals = [np.where(lo == 1.0, np.nan, grid(rows, key, payloads, swings, c))
                for c, lo in zip(configs, losts)]       # a lost flight's peaks are a crash's
        kept = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in vals])
        norm = (LogNorm(vmin=kept.min(), vmax=max(kept.max(), kept.min() * 10))
                if kept.size else LogNorm(1e-3, 1.0))
        cmap = plt.get_cmap('viridis').with_extremes(bad='0.85')
        for c, (cfg, v, lost) in enumerate(zip(configs, vals, losts)):
            ax = axes[r][c]
            im = ax.imshow(np.clip(v, norm.vmin, None), origin='lower', aspect='auto',
                           norm=norm, cmap=cmap)
            for i, j in zip(*np.nonzero(lost == 1.0)):
                ax.text(j, i, '✕', ha='center', va='center', color='red', fontsize=13)
            ax.set_xticks(range(len(swings)), [f'{s:g}' for s in swings])
            ax.set_yticks(range(len(payloads)), [f'{p * 1e3:g}' for p in payloads])
            ax.set(xlabel='swing time (s)', ylabel='payload (g)', title=f'{cfg}: {label}')
            if len(payloads) > 1:
                y = np.interp(limit_kg, payloads, np.arange(len(payloads)))
                ax.axhline(y, color='w', ls='--', lw=1)
            if THESIS_CASE[0] in payloads and THESIS_CASE[1] in swings:
                ax.plot(swings.index(THESIS_CASE[1]), payloads.index(THESIS_CASE[0]), 'o',
                        mfc='none', mec='orange', ms=18, mew=2)
            fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle(f'Flight envelope (✕ grey: lost control; dashed: fig. 4.4 limit at full reach, '
                 f'{limit_kg * 1e3:.0f} g; ring: thesis 25 g / 1 s)')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def summary(rows, configs, limit_kg: float, stats: dict) -> str:
    """Markdown: per configuration, inside count and the heaviest payload inside per swing;
    the thesis' case; this run's flights and throughput."""
    lines = ['# Flight envelope', '', f'fig. 4.4 limit at full reach: {limit_kg * 1e3:.1f} g', '',
             '| configuration | inside / flown | thesis 25 g / 1 s |', '|---|---:|---|']
    for c in configs:
        mine = [r for r in rows if r['config'] == c]
        inside = sum(bool(r['inside']) for r in mine)
        case = [r for r in mine if (r['payload_kg'], r['swing_s']) == THESIS_CASE]
        txt = ('—' if not case else
               ('inside' if case[0]['inside'] else 'lost control')
               + f", peak pitch {case[0]['peak_pitch_error_deg']:.1f}°, "
               f"peak position {case[0]['peak_position_error_m']:.2f} m")
        lines.append(f'| {c} | {inside} / {len(mine)} | {txt} |')
    lines += ['', f"this run: {stats['flown']} flown, {stats['skipped']} already in the journal, "
              f"{stats['wall_s']:.1f} s wall"
              + (f", {stats['flown'] / stats['wall_s']:.3f} flights/s" if stats['flown'] else '')
              + (f", {stats['cpu_s']:.1f} s CPU, {stats['cpu_s'] / stats['flown']:.2f} CPU s "
                 'per flight' if stats['flown'] and stats['cpu_s'] is not None else ''),
              '']
    return '\n'.join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='batch_flights', description=__doc__.split('\n')[0])
    p.add_argument('study', choices=('envelope',))
    p.add_argument('--out', type=Path, default=Path('out/envelope'))
    p.add_argument('--engine', choices=batch.ENGINES, default='processes')
    p.add_argument('--workers', type=int, default=None, help='processes (default: all cores)')
    p.add_argument('--address', default=None, help='Dask scheduler address (engine dask)')
    p.add_argument('--payloads-g', type=lambda s: _floats(s, '--payloads-g'),
                   default=DEFAULT_PAYLOADS_G)
    p.add_argument('--swings-s', type=lambda s: _floats(s, '--swings-s'),
                   default=DEFAULT_SWINGS_S)
    p.add_argument('--configs', default=','.join(envelope.CONFIGS),
                   help=f'comma-separated, of: {", ".join(envelope.CONFIGS)}')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--firmware-impl', choices=IMPLS, default='python',
                   help="the simulator's firmware: python (the model), c (the app's law), "
                        "compiled (the whole vehicle loop in C, same flights as c)")
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``batch_flights`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    configs = [c.strip() for c in args.configs.split(',') if c.strip()]
    bad = [c for c in configs if c not in envelope.CONFIGS]
    if bad or not configs:
        print(f'batch_flights: --configs: unknown {bad} (one of {list(envelope.CONFIGS)})',
              file=sys.stderr)
        return 2
    if args.swings_s and min(args.swings_s) <= 0.0:
        print('batch_flights: --swings-s must be > 0', file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print(f'batch_flights: --workers must be >= 1, got {args.workers}', file=sys.stderr)
        return 2
    payloads = [g / 1e3 for g in args.payloads_g]
    swings = list(args.swings_s)
    tasks = envelope.tasks(payloads, swings, configs, seed=args.seed,
                           firmware_impl=args.firmware_impl)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        stats = batch.run_batch(tasks, args.out / 'flights.csv', engine=args.engine,
                                workers=args.workers, address=args.address,
                                progress=not args.quiet)
    except AerialManipulatorError as exc:
        print(f'batch_flights: {exc}', file=sys.stderr)
        return 2
    ids = {t['id'] for t in tasks}
    rows = [r for r in batch.read_table(args.out / 'flights.csv') if r['id'] in ids]
    batch.write_table(rows, args.out / 'table.csv')
    limit = envelope.fig44_reach_limit_kg(batch.committed_configs()[0])
    plot_envelope(rows, payloads, swings, configs, limit, args.out / 'envelope.png')
    text = summary(rows, configs, limit, stats)
    (args.out / 'summary.md').write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
