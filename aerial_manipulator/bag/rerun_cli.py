"""``bag_rerun``: re-run a recorded flight through the estimator, feedforward and L1 offline.

    bag_rerun BAG -o OUT [--csv] [--namespace NS] [--set KEY=VALUE ...]
              [--vehicle-config FILE] [--feedforward-mode off|static|full] [--payload KG]
              [--ros-args -r __ns:=NS]

Writes a new bag (or, with ``--csv``, one CSV file) holding ``angular_acceleration``,
``angular_acceleration/backward_difference``, ``control/feedforward``, ``control/l1`` and
``l1/disturbance`` for every imu sample of the flight. ``--set`` overrides a vehicle-config
value before the run: a dotted key (``estimator.k_p_1_s=60``, ``l1.filter_bandwidth_rad_s=20``)
or a bare one when it names a single field (``k_p_1_s=60``). Errors are one line, exit code 1.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import yaml

from aerial_manipulator.bag.cli_args import split_ros_args
from aerial_manipulator.errors import AerialManipulatorError, ConfigError

PROG = 'bag_rerun'


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description='Feed a recorded flight through the '
                                'angular-acceleration estimator, feedforward and L1, offline.')
    p.add_argument('bag', help='input bag directory')
    p.add_argument('-o', '--output', required=True, help='output bag directory (or CSV file)')
    p.add_argument('--csv', action='store_true', help='write CSV instead of a bag')
    p.add_argument('--namespace', default='', help='vehicle namespace in the bag, e.g. /cf1 '
                   '(default: that of --ros-args -r __ns:=NS)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help='override a vehicle-config value (repeatable)')
    p.add_argument('--vehicle-config', default=None, metavar='FILE', help='vehicle YAML')
    p.add_argument('--feedforward-mode', choices=('off', 'static', 'full'), default=None)
    p.add_argument('--payload', type=float, default=None, metavar='KG',
                   help='modelled payload for the feedforward, kg')
    return p


def overrides_from_sets(sets: list[str]) -> dict:
    """``['estimator.k_p_1_s=60', 'k_i_1_s2=900']`` → a nested overrides mapping.

    Raises :class:`ConfigError` naming a malformed, unknown or ambiguous key.
    """
    from aerial_manipulator.vehicle_config import load_vehicle_config
    sections = {name: dataclasses.asdict(value)
                for name, value in vars(load_vehicle_config()).items()
                if dataclasses.is_dataclass(value)}
    nested: dict = {}
    for item in sets:
        key, sep, text = item.partition('=')
        if not sep or not key:
            raise ConfigError(f'--set {item!r}: expected KEY=VALUE')
        path = key.split('.')
        if len(path) == 1:
            owners = [s for s, fields in sections.items() if key in fields]
            if len(owners) != 1:
                where = 'no section' if not owners else 'sections ' + ', '.join(owners)
                raise ConfigError(f'--set {key!r}: {where} has it; write SECTION.{key}')
            path = [owners[0], key]
        node = nested
        for part in path[:-1]:
            node = node.setdefault(part, {})
        node[path[-1]] = yaml.safe_load(text)
    return nested


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``bag_rerun``; returns the process exit code."""
    own, ros_namespace = split_ros_args(sys.argv if argv is None else argv)
    opts = _parser().parse_args(own)
    opts.namespace = opts.namespace or ros_namespace
    try:
        from aerial_manipulator.bag.rerun import (
            Rerun, RerunOptions, load_inputs, write_bag, write_csv)
        from aerial_manipulator.vehicle_config import load_vehicle_config

        cfg = load_vehicle_config(opts.vehicle_config,
                                  overrides=overrides_from_sets(opts.set) or None)
        inputs = load_inputs(opts.bag, namespace=opts.namespace)
        if not inputs.samples['imu']:
            raise ConfigError(f'bag {opts.bag!r} has no imu samples under namespace '
                              f'{opts.namespace or "/"!r}')
        outputs = Rerun(cfg, RerunOptions(feedforward_mode=opts.feedforward_mode,
                                          payload_kg=opts.payload)).run(inputs)
        if opts.csv:
            rows = write_csv(outputs, opts.output)
        else:
            rows = write_bag(outputs, opts.output, namespace=opts.namespace)
            rows = rows['rosbag2_bagfile_information']['message_count']
    except (AerialManipulatorError, FileExistsError) as exc:
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return 1
    print(f'{PROG}: {len(inputs.samples["imu"])} imu samples ({inputs.rejected} input '
          f'messages rejected) -> {rows} output samples in {opts.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
