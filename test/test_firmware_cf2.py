"""cf2.bin from a clean copy of firmware/ and the pinned Crazyflie firmware tree (slow-ish:
the first build on a machine compiles the whole firmware, ~40 s quiet, 2–6 min on a loaded
2-core machine; later ones compile the app and link, ~5 s, reusing the tree's objects of the
previous build in the cache: :func:`~aerial_manipulator.firmware_app.cf2_build.work_app`).

The tree comes from ``$CRAZYFLIE_BASE`` or the pinned archive in ../shared/third_party
(extracted once into the cache), the ARM toolchain from PATH or apt (installed once, as
root). Without a tree the tests skip, saying so and naming CRAZYFLIE_BASE.

Memory bounds, from the link map: the whole image within the STM32F405's flash (1008 KiB for
the app), RAM (128 KiB) and CCM (64 KiB); the app's own objects nothing in CCM (it was
99 % full on the stock build), under 16 KiB of flash and 2 KiB of RAM (measured: 6.7 KiB and
0.7 KiB — the bounds leave room for the L1 log variables and the like, and catch an array
or a double-precision library pulled in by mistake).
"""
from __future__ import annotations

import pytest
import yaml

from aerial_manipulator.firmware_app import cf2_build as cb

pytestmark = pytest.mark.slow


@pytest.fixture(scope='module')
def cf2():
    try:
        base = cb.firmware_tree()
        cb.ensure_toolchain()
    except cb.Unavailable as e:
        pytest.skip(f'cf2 build not possible here ({e}); set CRAZYFLIE_BASE to a '
                    'crazyflie-firmware tree to run it')
    with cb.work_app(base) as app:
        # the app as a clean clone has it: no object of its own (the tree's are in build/)
        assert not list((app / 'src').rglob('*.o')) and not (app / 'built-in.o').exists()
        yield app, base, cb.build(app, base=base)


def test_cf2_bin_builds_with_werror_and_fits_the_chip(cf2):
    app, _, result = cf2
    data = result.binary.read_bytes()
    assert len(data) > 200_000 and data[:4] != b'\0\0\0\0'   # a vector table, not a stub
    use = cb.memory_use(result.map_file.read_text())
    print(f'\ncf2 memory (link map): {use}')
    for region, (_, size) in cb.REGIONS.items():
        assert 0 < use['total'][region] <= size, region
    assert use['app']['ccm'] == 0
    assert 1_000 < use['app']['flash'] < 16 * 1024
    assert 0 < use['app']['ram'] < 2 * 1024
    assert '-Werror' in (app / 'Kbuild').read_text()
    assert 'am_controller.o' in result.log and 'cf2.bin' in result.log


def test_a_changed_gain_in_the_yaml_rebuilds_the_app_and_changes_the_binary(cf2, tmp_path):
    app, base, first = cf2
    before = first.binary.read_bytes()
    same = cb.build(app, base=base)
    assert 'am_params.o' not in same.log and same.binary.read_bytes() == before
    data = yaml.safe_load((cb.REPO / 'config' / 'vehicle.yaml').read_text())
    data['baseline_pi']['k_p1'][1] = 0.02
    changed_yaml = tmp_path / 'vehicle.yaml'
    changed_yaml.write_text(yaml.safe_dump(data))
    changed = cb.build(app, base=base, vehicle_yaml=changed_yaml)
    assert 'am_params.o' in changed.log
    assert changed.binary.read_bytes() != before
    header = (app / 'build' / 'generated' / 'am_vehicle_config.h').read_text()
    assert '#define AM_CFG_K_P1 {0.01188f, 0.02f, 0.0104f}' in header
