"""The flight envelope: which payloads and arm swing times the controlled vehicle survives.

The thesis' fig. 4.4 (:mod:`aerial_manipulator.design.payload_map`) maps the heaviest tip
payload for a *static* level hover over the workspace. This map flies it: the 5.1.3 manoeuvre
of :func:`~aerial_manipulator.sim.scenarios.fig53_scenarios` (b) — an unmodelled tip payload
carried from hanging to full reach forward (held 2 s), then swung to full reach backward in
``swing_s`` seconds, zero pitch reference with altitude hold, no radio in the loop —
for each payload mass × swing time × configuration:

* ``baseline``: the PI baseline alone;
* ``feedforward``: + the arm feedforward (which does not know the payload);
* ``feedforward + L1``: + the L1 adaptive augmentation.

Each flight yields the peak pitch error (deg) and peak position error (m) from the start of
the swing to 2 s after its end, and ``lost`` (scenarios.metrics: |roll| or |pitch| > 60°,
the airframe below 0.2 m, or MuJoCo diverged). A point is *inside* the envelope when control
is not lost. The swing passes full horizontal reach, where fig. 4.4's limit is lowest
(the pitch moment binds: :func:`fig44_reach_limit_kg`), so the payload axis spans 0 to past
that limit.

Tasks are plain dicts (picklable, one CSV row each) for :mod:`aerial_manipulator.sim.batch`;
a task with a ``firmware_impl`` field flies that simulator (``'c'``, or ``'compiled'``: the
same flight with the vehicle loop compiled, :mod:`aerial_manipulator.sim.compiled`), one
without it the Python firmware model.
"""
from __future__ import annotations

import math

import numpy as np

from aerial_manipulator.errors import InputError
from aerial_manipulator.sim import scenarios as sc
from aerial_manipulator.sim.compiled import IMPLS

#: configuration name -> (feedforward mode, L1 on)
CONFIGS = {'baseline': ('off', False), 'feedforward': ('full', False),
           'feedforward + L1': ('full', True)}
SWING_START_S = 5.0     # as fig. 5.3 (b): reach forward over 1–3 s, settled 2 s, swing at 5 s
AFTER_SWING_S = 2.0     # the metrics window runs on this long after the swing ends
_THESIS_SIM = {'radio': {'latency_s': 0.0}}


def fig44_reach_limit_kg(vcfg) -> float:
    """Fig. 4.4's heaviest payload with both links at full horizontal reach (kg): the lowest
    point of the map on this swing's path (the pitch moment binds there)."""
    from aerial_manipulator.design.payload_map import PayloadModel, payload_limits
    a = np.array([-math.pi / 2, math.pi / 2])
    lim = payload_limits(PayloadModel.from_config(vcfg), a, a).payload_kg
    return float(lim.min())


def scenario(payload_kg: float, swing_s: float, config: str, seed: int = 0) -> sc.Scenario:
    """The envelope flight of one grid point (see the module doc)."""
    ff, l1 = CONFIGS[config]
    end = SWING_START_S + swing_s + AFTER_SWING_S
    return sc.Scenario(f'envelope {config}, {payload_kg * 1e3:.1f} g, {swing_s:g} s', end,
                       sc.swing_profile(SWING_START_S, duration=swing_s), feedforward=ff,
                       l1=l1, payload_kg=payload_kg, metric_window_s=(SWING_START_S, end),
                       sim_overrides=_THESIS_SIM, gravity_reference=sc.GRAVITY_REFERENCE,
                       seed=seed)


def tasks(payloads_kg, swings_s, configs=tuple(CONFIGS), *, seed: int = 0,
          firmware_impl: str = 'python') -> list[dict]:
    """The grid as batch tasks: ids ``e<payload index>-<swing index>-<config index>``;
    ``firmware_impl`` other than 'python' is a field of every task (see the module doc)."""
    if firmware_impl not in IMPLS:
        raise InputError(f'unknown firmware_impl {firmware_impl!r} (one of {list(IMPLS)})')
    impl = {} if firmware_impl == 'python' else {'firmware_impl': firmware_impl}
    out = []
    for i, m in enumerate(payloads_kg):
        for j, t in enumerate(swings_s):
            for k, c in enumerate(configs):
                if c not in CONFIGS:
                    raise InputError(f'unknown configuration {c!r} (one of {list(CONFIGS)})')
                out.append({'id': f'e{i:02d}-{j:02d}-{k}', 'study': 'envelope',
                            'payload_kg': float(m), 'swing_s': float(t), 'config': c,
                            'seed': int(seed), **impl})
    return out


def fly(task: dict, vcfg, scfg) -> dict:
    """One envelope flight: the task's fields plus its metrics (peak pitch error deg, peak
    position error m, RMS pitch error deg, lost, inside)."""
    s = scenario(task['payload_kg'], task['swing_s'], task['config'], task['seed'])
    m = sc.metrics(sc.run_scenario(vcfg, scfg, s,
                                   firmware_impl=task.get('firmware_impl', 'python')))
    return {**task, 'peak_pitch_error_deg': m['peak_pitch_error_deg'],
            'rms_pitch_error_deg': m['rms_pitch_error_deg'],
            'peak_position_error_m': m['peak_position_error_m'],
            'lost': m['lost'], 'inside': not m['lost']}
