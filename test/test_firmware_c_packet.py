"""The vehicle app's C receiver (firmware/src/law/am_rx.c) against the packet rules 1–6 of
aerial_manipulator.crazyflie.appchannel_packet, and against the Python receiver on random
packet streams; the servo mapping against its closed form."""
from __future__ import annotations

import struct

import numpy as np
import pytest

from aerial_manipulator.crazyflie import appchannel_packet as ap
from aerial_manipulator.crazyflie.vehicle_app import AugmentationReceiver
from aerial_manipulator.crazyflie.vehicle_app_c import CAugmentationReceiver
from aerial_manipulator.firmware_app import claw
from aerial_manipulator.vehicle_config import load_vehicle_config

MS = 1000   # µs


@pytest.fixture(scope='module')
def lib():
    return claw.load()


def _cmd(seq, torque=(0.0, 0.01, 0.0), servo=(0.1, -0.2), **kw) -> bytes:
    return ap.encode_command(ap.AugmentationCommand(seq, torque, servo, **kw))


def test_half_floats_decode_exactly_for_every_bit_pattern(lib):
    bits = np.arange(65536, dtype=np.uint16)
    want = bits.view(np.float16).astype(np.float32)
    got = np.array([lib.am_half_to_float(int(b)) for b in bits], dtype=np.float32)
    nan = np.isnan(want)
    assert np.array_equal(np.isnan(got), nan)
    assert np.array_equal(got[~nan].view(np.uint32), want[~nan].view(np.uint32))


def test_seq_is_newer_as_rule_2_with_the_wrap(lib):
    for last in (0, 1, 32767, 32768, 65535):
        for d in (0, 1, 2, 32766, 32767, 32768, 32769, 65535):
            seq = (last + d) % 65536
            assert bool(lib.am_seq_is_newer(seq, last)) == ap.seq_is_newer(seq, last), (seq, last)


@pytest.mark.parametrize('data,ack', [
    (_cmd(7)[:14], True), (_cmd(7) + b'\0', True),            # wrong length, header readable
    (_cmd(7)[:3], False), (b'', False),                        # too short to read seq
    (b'\x02' + _cmd(7)[1:], False), (_cmd(7)[:1] + b'\x02' + _cmd(7)[2:], False),
    (_cmd(7)[:4] + b'\x08' + _cmd(7)[5:], True),               # reserved flag bit
    (_cmd(7)[:5] + struct.pack('<e', float('inf')) + _cmd(7)[7:], True),   # torque not finite
])
def test_rule_1_refuses_a_malformed_packet(lib, data, ack):
    rx = claw.CReceiver(lib)
    out = rx.receive(data, 0)
    assert rx.rx.refused == 1 and rx.rx.accepted == 0 and rx.torque(0) == (0.0, 0.0, 0.0)
    assert out == (ap.encode_ack(ap.AugmentationAck(7, ap.ACK_REFUSED)) if ack else None)


def test_rule_2_drops_older_and_duplicate_seq_wraps_and_restarts_after_the_timeout(lib):
    rx = claw.CReceiver(lib, 100)
    assert rx.receive(_cmd(65534, torque=(0, 0.01, 0)), 0)is None and rx.rx.accepted == 1
    rx.receive(_cmd(65534, torque=(0, 0.02, 0)), 1 * MS)        # duplicate
    rx.receive(_cmd(65000, torque=(0, 0.03, 0)), 2 * MS)        # older
    assert rx.rx.refused == 2 and rx.torque(3 * MS)[1] == pytest.approx(0.01, rel=1e-3)
    rx.receive(_cmd(65535), 3 * MS)
    rx.receive(_cmd(0, torque=(0, 0.04, 0)), 4 * MS)            # wraps at 65536
    assert rx.rx.accepted == 3 and rx.torque(4 * MS)[1] == pytest.approx(0.04, rel=1e-3)
    rx.receive(_cmd(5), 104 * MS)                               # 100 ms later: not yet stale
    rx.receive(_cmd(3, torque=(0, 0.05, 0)), 104 * MS + 1)      # older: dropped
    assert rx.rx.accepted == 4
    rx.receive(_cmd(2, torque=(0, 0.06, 0)), 204 * MS + 1)      # > 100 ms after: any seq
    assert rx.rx.accepted == 5 and rx.torque(204 * MS + 1)[1] == pytest.approx(0.06, rel=1e-3)


@pytest.mark.parametrize('timeout_ms', [100, 40])
def test_rule_4_holds_the_torque_then_zeroes_it_after_timeout_ms(lib, timeout_ms):
    rx = claw.CReceiver(lib, 100)
    rx.timeout_ms = timeout_ms
    torque = (-0.0123, 0.0456, 0.00789)
    rx.receive(_cmd(1, torque=torque), 50 * MS)
    want = [struct.unpack('<e', struct.pack('<e', v))[0] for v in torque]
    assert rx.torque(50 * MS) == pytest.approx(want, rel=1e-7)
    assert rx.torque((50 + timeout_ms) * MS) == pytest.approx(want, rel=1e-7)
    assert rx.torque((50 + timeout_ms) * MS + 1) == (0.0, 0.0, 0.0)
    rx.receive(_cmd(2, torque_valid=False), (50 + timeout_ms) * MS - 1)   # servo-only: no hold
    assert rx.torque((50 + timeout_ms) * MS + 1) == (0.0, 0.0, 0.0)


def test_rule_5_servo_commands_are_held_and_clamped_to_the_travel(lib):
    rx = claw.CReceiver(lib)
    rx.receive(_cmd(1, servo=(0.5, -3.0)), 0)
    rx.receive(_cmd(2, servo=(1.0, 1.0), servos_valid=False), 1 * MS)     # not valid: held
    rx.receive(_cmd(3), 10_000 * MS)                                      # much later: held
    assert rx.servo_rad == pytest.approx((0.1, -0.2), rel=1e-6)
    rx.receive(_cmd(4, servo=(0.5, -3.0)), 10_001 * MS)
    assert rx.servo_rad == pytest.approx((0.5, -3.0), rel=1e-6)
    lo, hi = load_vehicle_config().manipulator.joint2_limits_rad
    assert claw.servo_pulse_us(lib, 1, rx.servo_rad[1]) == claw.servo_pulse_us(lib, 1, lo)
    assert claw.servo_pulse_us(lib, 1, 3.0) == claw.servo_pulse_us(lib, 1, hi)


def test_servo_pulse_is_the_closed_form(lib):
    from aerial_manipulator.crazyflie.vehicle_app import servo_pulse_us
    cfg = load_vehicle_config()
    pwm, m = cfg.servo_pwm, cfg.manipulator
    limits = (m.joint1_limits_rad, m.joint2_limits_rad)
    for i in (0, 1):
        for a in np.linspace(-2.5, 2.5, 101):
            lo, hi = limits[i]
            us = round(pwm.centre_us[i] + pwm.gain_us_per_rad[i] * min(max(a, lo), hi))
            want = min(max(us, pwm.min_us), pwm.max_us)
            assert claw.servo_pulse_us(lib, i, a) == pytest.approx(want, abs=1), (i, a)
            # the virtual Crazyflie's model of the app logs the C law's pulse
            assert servo_pulse_us(cfg, i, a) == claw.servo_pulse_us(lib, i, a), (i, a)
    assert claw.servo_pulse_us(lib, 0, 0.0) == 1500
    assert claw.servo_pulse_us(lib, 0, float('nan')) == 1500


def test_rule_6_acks_carry_the_seq_and_the_status_bits(lib):
    rx = claw.CReceiver(lib)
    assert rx.receive(_cmd(9, ack_requested=True), 0) == ap.encode_ack(ap.AugmentationAck(
        9, ap.ACK_TORQUE_TIMED_OUT | ap.ACK_TORQUE_APPLIED | ap.ACK_SERVOS_COMMANDED))
    assert rx.receive(_cmd(10, servos_valid=False, ack_requested=True), 10 * MS) == \
        ap.encode_ack(ap.AugmentationAck(10, ap.ACK_TORQUE_APPLIED))
    assert rx.receive(_cmd(11, torque_valid=False, ack_requested=True), 300 * MS) == \
        ap.encode_ack(ap.AugmentationAck(11, ap.ACK_TORQUE_TIMED_OUT | ap.ACK_SERVOS_COMMANDED))
    assert rx.receive(_cmd(12), 301 * MS) is None                        # no ack asked


def _random_packet(rng, seq):
    if rng.random() < 0.15:                 # a corrupted one
        data = bytearray(_cmd(seq))
        i = int(rng.integers(0, len(data)))
        data[i] ^= 1 << int(rng.integers(0, 8))
        return bytes(data[:int(rng.integers(0, 17))] if rng.random() < 0.3 else data)
    torque = tuple(rng.uniform(-0.2, 0.2, 3))
    servo = tuple(rng.uniform(-3.0, 3.0, 2))
    flags = rng.random(3) < (0.8, 0.7, 0.5)
    return _cmd(seq, torque, servo, torque_valid=bool(flags[0]), servos_valid=bool(flags[1]),
                ack_requested=bool(flags[2]))


def test_c_receiver_equals_the_python_receiver_on_random_streams(lib):
    """2000 packets: seq jumps back and forth and wraps, gaps across the timeout, corrupted
    bytes; acks equal byte for byte, torques exactly (binary16 → float32 is exact), servos
    within float32 (count · 1e-4 rounded once)."""
    rng = np.random.default_rng(5)
    py, c = AugmentationReceiver(timeout_s=0.1), CAugmentationReceiver(lib, timeout_s=0.1)
    seq, t_us = 65000, 0
    for k in range(2000):
        seq = (seq + int(rng.choice([1, 1, 1, 2, 0, -1, -40000, 30000]))) % 65536
        t_us += int(rng.choice([1, 2, 10, 99, 101, 250])) * MS + int(rng.integers(-400, 400))
        data, t = _random_packet(rng, seq), t_us * 1e-6
        assert c.receive(data, t) == py.receive(data, t), k
        probe = t + float(rng.choice([0.0, 0.05, 0.0999, 0.1001]))
        np.testing.assert_array_equal(c.torque(probe), py.torque(probe).astype(np.float32))
        assert (c.servo_rad is None) == (py.servo_rad is None)
        if py.servo_rad is not None:
            np.testing.assert_allclose(c.servo_rad, py.servo_rad, rtol=1e-6, atol=1e-7)
        assert (c.accepted, c.refused, c.last_seq_applied) == \
            (py.accepted, py.refused, py.last_seq_applied), k
