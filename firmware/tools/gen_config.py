#!/usr/bin/env python3
"""Write firmware's am_vehicle_config.h from config/vehicle.yaml (run by the Makefile).

Usage: gen_config.py VEHICLE_YAML OUT_HEADER. The file is rewritten only when its text
changes, so make rebuilds the app exactly when a number in the YAML changed.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from aerial_manipulator.firmware_app.config_header import render_header  # noqa: E402
from aerial_manipulator.vehicle_config import load_vehicle_config  # noqa: E402


def main(argv) -> int:
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    text = render_header(load_vehicle_config(argv[1]))
    out = Path(argv[2])
    out.parent.mkdir(parents=True, exist_ok=True)
    if not out.exists() or out.read_text() != text:
        out.write_text(text)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
