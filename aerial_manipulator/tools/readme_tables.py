"""The node-parameter table of ``docs/parameters.md``, generated from the nodes' own parameter
dataclasses.

    python -m aerial_manipulator.tools.readme_tables            # print the table
    python -m aerial_manipulator.tools.readme_tables --write    # replace it in docs/parameters.md

The table lives between ``<!-- params:begin -->`` and ``<!-- params:end -->``;
``test/test_docs.py`` fails when it no longer matches the code.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

BEGIN, END = '<!-- params:begin -->', '<!-- params:end -->'
DOC = Path(__file__).resolve().parents[2] / 'docs' / 'parameters.md'
# Executable → 'module:Class' of every node with a parameter dataclass (PARAMS).
NODE_CLASSES = {
    'mocap_node': 'aerial_manipulator.nodes.mocap_node:MocapNode',
    'accel_estimator_node': 'aerial_manipulator.nodes.accel_estimator_node:AccelEstimatorNode',
    'feedforward_node': 'aerial_manipulator.nodes.feedforward_node:FeedforwardNode',
    'l1_node': 'aerial_manipulator.nodes.l1_node:L1Node',
    'sim_node': 'aerial_manipulator.nodes.sim_node:SimNode',
    'bridge_node': 'aerial_manipulator.nodes.bridge_node:BridgeNode',
    'virtual_crazyflie': 'aerial_manipulator.nodes.virtual_crazyflie_node:VirtualCrazyflieNode',
}
COMMON = ('vehicle_config', 'diagnostics_period_s', 'max_future_stamp_s', 'log_throttle_s')


def _range(meta: dict) -> str:
    if meta.get('choices'):
        return ' \\| '.join(meta['choices'])
    lo, hi = meta.get('lo'), meta.get('hi')
    if lo is None and hi is None:
        return ''
    return f'[{lo}, {hi}]'


def _row(name: str, f, tp, meta: dict) -> str:
    default = repr(f.default) if isinstance(f.default, str) else f'{f.default}'
    desc = meta.get('description', '').replace('|', '\\|')
    return f'| `{name}` | {tp.__name__} | `{default}` | {_range(meta)} | {desc} |'


def node_params(path: str):
    """[(name, field, type, meta)] of the PARAMS dataclass of ``module:Class``."""
    import dataclasses
    import typing
    module, _, cls = path.partition(':')
    params_cls = getattr(importlib.import_module(module), cls).PARAMS
    hints = typing.get_type_hints(params_cls)
    return [(f.name, f, hints[f.name], dict(f.metadata)) for f in dataclasses.fields(params_cls)]


def table() -> str:
    """Markdown: the parameters every node shares, then each node's own."""
    lines = []
    header = ['| parameter | type | default | range | meaning |', '|---|---|---|---|---|']
    first = node_params(NODE_CLASSES['mocap_node'])
    lines += ['**Every node** (also `use_sim_time`):', '', *header]
    lines += [_row(n, f, t, m) for n, f, t, m in first if n in COMMON]
    for exe, path in NODE_CLASSES.items():
        rows = [_row(n, f, t, m) for n, f, t, m in node_params(path) if n not in COMMON]
        if rows:
            lines += ['', f'**`{exe}`**', '', *header, *rows]
    return '\n'.join(lines)


def replace_in(text: str, new_table: str) -> str:
    """``text`` with the block between the markers replaced by ``new_table``."""
    if BEGIN not in text or END not in text:
        raise ValueError(f'no {BEGIN} ... {END} block to replace')
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f'{head}{BEGIN}\n{new_table}\n{END}{tail}'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--write', action='store_true', help='replace the table in docs/parameters.md')
    ap.add_argument('--doc', default=str(DOC))
    args = ap.parse_args(argv)
    t = table()
    if not args.write:
        print(t)
        return 0
    p = Path(args.doc)
    p.write_text(replace_in(p.read_text(), t))
    print(f'updated {p}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
