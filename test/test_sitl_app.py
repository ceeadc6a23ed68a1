"""The vehicle app (``firmware/``) inside the real firmware (SITL), through plain cflib: its
parameter and log groups beside the stock ones, the out-of-tree controller flying, and the
packet rules of :mod:`aerial_manipulator.crazyflie.appchannel_packet` against the running
firmware. Slow: one build of the app into the firmware (cached) and one ~15 s flight."""
from __future__ import annotations

import queue
import time

import pytest

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from aerial_manipulator.crazyflie import appchannel_packet as ap
from aerial_manipulator.vehicle_config import load_vehicle_config
from sitl_support import ExtposeFeeder, Hover, app_binary, needs_sitl, running_hub

pytestmark = [needs_sitl, pytest.mark.slow]
cflib.crtp.init_drivers()
_LOGS = ('amctl.augY', 'amctl.seq', 'amapp.refused', 'amapp.s1Us', 'stateEstimate.z')


def _send(cf, acks, **kw):
    kw.setdefault('servo_rad', (0.5, 0.0))              # rule 5: the servos hold this
    cf.appchannel.send_packet(ap.encode_command(ap.AugmentationCommand(**kw)))
    if kw.get('ack_requested'):
        return ap.decode_ack(acks.get(timeout=2.0))
    return None


def _latest(rows, after_s: float = 0.05):
    """The newest log row at least ``after_s`` of wall time after now (a fresh sample)."""
    t = time.monotonic()
    while not rows or rows[-1][0] < t + after_s:
        time.sleep(0.005)
    return rows[-1][1]


@pytest.mark.filterwarnings('ignore::DeprecationWarning', 'ignore::UserWarning')
def test_the_app_flies_in_the_real_firmware_and_keeps_the_packet_rules(tmp_path):
    binary = app_binary()
    pwm = load_vehicle_config().servo_pwm
    with running_hub(tmp_path, binary=binary) as hub, \
            SyncCrazyflie(hub.uri, cf=Crazyflie(rw_cache=str(tmp_path / 'toc'))) as scf:
        cf = scf.cf
        scf.wait_for_params()
        assert {'amctl', 'amapp', 'stabilizer', 'kalman', 'supervisor'} <= set(cf.log.toc.toc)
        assert cf.param.get_value('amapp.version') == str(ap.VERSION)
        assert cf.param.get_value('stabilizer.controller') == '5'   # OutOfTree in this fork
        timeout_ms = int(cf.param.get_value('amapp.timeoutMs'))
        rows = []
        lc = LogConfig('app', period_in_ms=10)
        for name in _LOGS:
            lc.add_variable(name)
        lc.data_received_cb.add_callback(lambda ts, d, _: rows.append((time.monotonic(), d)))
        cf.log.add_config(lc)
        lc.start()
        acks = queue.Queue()
        cf.appchannel.packet_received.add_callback(acks.put)
        with ExtposeFeeder(hub, cf), Hover(cf, 0.6):
            time.sleep(1.0)
            cf.platform.send_arming_request(True)
            time.sleep(3.0)
            assert _latest(rows)['stateEstimate.z'] > 0.4, 'the app did not take off'
            # rules 3 and 6: torque held and added (visible in amctl), ack of the same seq
            ack = _send(cf, acks, seq=10, torque_nm=(0.0, 0.01, 0.0), ack_requested=True)
            assert ack.seq == 10 and ack.status & 0b011 == 0b011      # applied, servos
            row = _latest(rows)
            assert row['amctl.augY'] == pytest.approx(0.01, abs=1e-5)   # binary16 of 0.01
            assert row['amctl.seq'] == 10
            # rule 5: servo 1 at centre + gain · 0.5 rad, and the physics' servo moves
            assert row['amapp.s1Us'] == round(pwm.centre_us[0] + pwm.gain_us_per_rad[0] * 0.5)
            assert hub.servo_pulses[0] == row['amapp.s1Us']
            refused = row['amapp.refused']
            # rule 2: a duplicate seq is dropped (torque unchanged, counted refused); every
            # check follows a fresh valid packet by < 100 ms, inside the app's timeout
            _send(cf, acks, seq=11, torque_nm=(0.0, 0.01, 0.0))
            _send(cf, acks, seq=11, torque_nm=(0.0, 0.02, 0.0))
            row = _latest(rows, 0.03)
            assert row['amctl.augY'] == pytest.approx(0.01, abs=1e-5)
            assert row['amapp.refused'] == refused + 1
            # rule 1: a malformed packet (14 bytes) is refused, with a refusing ack
            _send(cf, acks, seq=12, torque_nm=(0.0, 0.01, 0.0))
            bad = ap.encode_command(ap.AugmentationCommand(seq=13, ack_requested=True))[:14]
            cf.appchannel.send_packet(bad)
            ack = ap.decode_ack(acks.get(timeout=2.0))
            assert ack.seq == 13 and ack.status & 0b100
            row = _latest(rows, 0.0)
            assert row['amapp.refused'] == refused + 2
            assert row['amctl.seq'] == 12
            # rule 4: nothing for amapp.timeoutMs -> zero torque (the app's own timeout)
            _send(cf, acks, seq=14, torque_nm=(0.0, 0.01, 0.0))
            t_last = time.monotonic()
            while time.monotonic() < t_last + 0.5:
                time.sleep(0.01)
            zero_at = next(t for t, d in rows if t > t_last and d['amctl.augY'] == 0.0)
            # bound: the timeout plus one log period and one 500 Hz cycle, plus 40 ms of
            # link and scheduling on a loaded host
            assert 0.0 < zero_at - t_last < timeout_ms / 1000.0 + 0.06, zero_at - t_last
            assert _latest(rows)['stateEstimate.z'] > 0.4           # still flying
            assert abs(hub.sim.plant.servo_state.angle[0] - 0.5) < 0.05   # the servo got there
        lc.stop()
