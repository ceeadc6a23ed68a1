"""Figures of the design tools: workspace outline and the payload heatmap (thesis fig. 4.4).

Matplotlib with the non-interactive Agg backend; every function writes one PNG and returns
its path. Axes are the body x–z plane from the first joint A, in cm (x forward, z up).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

import numpy as np  # noqa: E402

from aerial_manipulator.design.payload_map import LIMIT_NAMES, PayloadMap  # noqa: E402
from aerial_manipulator.design.workspace import Workspace  # noqa: E402

_CM = 100.0
_BINDING_COLOURS = ('#4c72b0', '#dd8452', '#55a868', '#c44e52')


def _outline(ax, ws: Workspace, **kw) -> None:
    for i, loop in enumerate(ws.loops_xz_m):
        closed = np.vstack([loop, loop[:1]]) * _CM
        ax.plot(closed[:, 0], closed[:, 1], label='workspace' if i == 0 else None, **kw)


def _frame(ax, airframe_half_span_m: float) -> None:
    ax.plot([-airframe_half_span_m * _CM, airframe_half_span_m * _CM], [0.0, 0.0],
            color='0.25', lw=4, solid_capstyle='round', label='airframe (rotor span)')
    ax.plot(0.0, 0.0, 'ko', ms=4)
    ax.annotate('A', (0.0, 0.0), textcoords='offset points', xytext=(4, 4))
    ax.set_xlabel('x (cm, forward)')
    ax.set_ylabel('z (cm, up)')
    ax.set_aspect('equal')
    ax.grid(alpha=0.3)


def plot_workspace(ws: Workspace, path, *, airframe_half_span_m: float = 0.0) -> Path:
    """The outline with the thesis' limit sweeps it was built from."""
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    _outline(ax, ws, color='0.8', lw=5.0, zorder=1)
    for name, curve in ws.limit_sweeps_xz_m.items():
        ax.plot(curve[:, 0] * _CM, curve[:, 1] * _CM, '-', lw=1.0, label=name, zorder=2)
    _frame(ax, airframe_half_span_m)
    ax.set_title(f'Arm workspace: area {ws.area_m2 * 1e4:.0f} cm², reach '
                 f'{ws.reach_m[0] * _CM:.1f}–{ws.reach_m[1] * _CM:.1f} cm from A', fontsize=10)
    ax.legend(fontsize=7, loc='upper left', bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    return _save(fig, path)


def plot_payload_map(pmap: PayloadMap, path, *, airframe_half_span_m: float = 0.0) -> Path:
    """Heatmap of the payload limit (g) with the workspace outline, and the binding limit."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11.0, 4.0), constrained_layout=True)
    x, z = pmap.x_m * _CM, pmap.z_m * _CM
    grams = pmap.payload_kg * 1e3
    mesh = ax.pcolormesh(x, z, grams, shading='nearest', cmap='viridis',
                         norm=matplotlib.colors.LogNorm(vmin=max(np.nanmin(grams), 1.0),
                                                        vmax=np.nanmax(grams)))
    fig.colorbar(mesh, ax=ax, label='max payload for level hover (g)', shrink=0.85)
    levels = [v for v in (100, 150, 200, 300, 500, 1000) if np.nanmin(grams) < v < np.nanmax(grams)]
    if levels:
        cs = ax.contour(x, z, grams, levels=levels, colors='w', linewidths=0.6)
        ax.clabel(cs, fmt='%d g', fontsize=6)
    _outline(ax, pmap.workspace, color='r', lw=1.4)
    _frame(ax, airframe_half_span_m)
    s = pmap.summary()
    ax.set_title(f'Payload map: {s["min_payload_kg"] * 1e3:.0f} g anywhere, '
                 f'{s["max_payload_kg"] * 1e3:.0f} g hanging down', fontsize=10)
    ax.legend(fontsize=7, loc='upper right')
    cmap = ListedColormap(_BINDING_COLOURS)
    code = np.where(pmap.binding >= 0, pmap.binding, np.nan)
    bx.pcolormesh(x, z, code, shading='nearest', cmap=cmap, vmin=-0.5, vmax=3.5)
    for i, name in enumerate(LIMIT_NAMES):
        bx.plot([], [], 's', color=_BINDING_COLOURS[i], label=f'{name} binds')
    _outline(bx, pmap.workspace, color='k', lw=1.0)
    _frame(bx, airframe_half_span_m)
    bx.set_title('Which limit binds', fontsize=10)
    bx.legend(fontsize=7, loc='upper right')
    return _save(fig, path)


def _save(fig, path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=100, bbox_inches='tight')
    plt.close(fig)
    return p
