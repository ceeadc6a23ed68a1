"""The augmentation packet: layout, round trip, bad input, and the vehicle app's rules."""
from __future__ import annotations

import struct

import numpy as np
import pytest

from aerial_manipulator.crazyflie import appchannel_packet as ap
from aerial_manipulator.crazyflie.protocol import MAX_PAYLOAD
from aerial_manipulator.crazyflie.vehicle_app import AugmentationReceiver
from aerial_manipulator.errors import InputError


def test_layout_is_the_documented_one():
    cmd = ap.AugmentationCommand(seq=0x1234, torque_nm=(0.5, -0.25, 0.125),
                                 servo_rad=(1.5, -0.0003), ack_requested=True)
    data = ap.encode_command(cmd)
    assert len(data) == 15 <= MAX_PAYLOAD
    assert data[0] == 1 and data[1] == 0x01
    assert data[2:4] == b'\x34\x12'                      # little-endian seq
    assert data[4] == 0x07                               # torque, servos, ack
    assert struct.unpack('<3e', data[5:11]) == (0.5, -0.25, 0.125)
    assert struct.unpack('<2h', data[11:15]) == (15000, -3)


def test_round_trip_within_the_quantisation():
    rng = np.random.default_rng(3)
    for seq in (0, 1, 65535):
        torque = rng.uniform(-0.3, 0.3, 3)
        servo = rng.uniform(-1.7, 1.7, 2)
        out = ap.decode_command(ap.encode_command(
            ap.AugmentationCommand(seq, tuple(torque), tuple(servo), True, False)))
        assert out.seq == seq and out.torque_valid and not out.servos_valid
        # binary16: 11-bit significand -> relative error <= 2^-11
        np.testing.assert_allclose(out.torque_nm, torque, rtol=2 ** -11, atol=1e-7)
        np.testing.assert_allclose(out.servo_rad, servo, atol=0.5e-4 + 1e-12)


def test_ack_round_trip():
    data = ap.encode_ack(ap.AugmentationAck(seq=513, status=ap.ACK_TORQUE_APPLIED))
    assert len(data) == 5 and data[1] == ap.TYPE_ACK
    assert ap.decode_ack(data) == ap.AugmentationAck(513, 1)


@pytest.mark.parametrize('kwargs, match', [
    ({'seq': 70000}, 'seq'),
    ({'seq': 1, 'torque_nm': (0.0, float('nan'), 0.0)}, 'torque_nm'),
    ({'seq': 1, 'torque_nm': (0.0, 0.0)}, 'torque_nm'),
    ({'seq': 1, 'torque_nm': (1e6, 0.0, 0.0)}, 'torque_nm'),
    ({'seq': 1, 'servo_rad': (4.0, 0.0)}, 'servo_rad'),
])
def test_encode_refuses_what_the_layout_cannot_carry(kwargs, match):
    with pytest.raises(InputError, match=match):
        ap.encode_command(ap.AugmentationCommand(**kwargs))


def test_decode_names_what_is_wrong():
    good = bytearray(ap.encode_command(ap.AugmentationCommand(seq=5)))
    with pytest.raises(InputError, match='15 bytes'):
        ap.decode_command(bytes(good[:-1]))
    with pytest.raises(InputError, match='version'):
        ap.decode_command(bytes([2]) + bytes(good[1:]))
    with pytest.raises(InputError, match='type'):
        ap.decode_command(bytes(good[:1]) + bytes([0x02]) + bytes(good[2:]))
    with pytest.raises(InputError, match='reserved'):
        ap.decode_command(bytes(good[:4]) + bytes([0x80]) + bytes(good[5:]))
    with pytest.raises(InputError, match='not finite'):
        ap.decode_command(bytes(good[:5]) + struct.pack('<e', float('inf')) + bytes(good[7:]))
    with pytest.raises(InputError, match='bytes'):
        ap.decode_command('not bytes')


def test_sequence_numbers_wrap():
    assert ap.seq_is_newer(0, 65535)
    assert ap.seq_is_newer(10, 5)
    assert not ap.seq_is_newer(5, 5)
    assert not ap.seq_is_newer(5, 10)


def _cmd(seq, torque=(0.0, 0.02, 0.0), **kw):
    return ap.encode_command(ap.AugmentationCommand(seq, torque, (0.1, -0.2), **kw))


def test_receiver_holds_then_drops_the_torque_after_its_timeout():
    rx = AugmentationReceiver(timeout_s=0.1)
    rx.receive(_cmd(1), t_s=1.0)
    np.testing.assert_allclose(rx.torque(1.05), [0.0, 0.02, 0.0], rtol=1e-3)
    np.testing.assert_allclose(rx.servo_rad, [0.1, -0.2])
    assert np.all(rx.torque(1.101) == 0.0)
    np.testing.assert_allclose(rx.servo_rad, [0.1, -0.2])   # servos hold


def test_receiver_drops_duplicates_and_acks_on_request():
    rx = AugmentationReceiver(timeout_s=0.1)
    assert rx.receive(_cmd(7), 0.0) is None
    assert rx.receive(_cmd(7, (0.0, 0.05, 0.0)), 0.01) is None   # duplicate seq: refused
    np.testing.assert_allclose(rx.torque(0.02)[1], 0.02, rtol=1e-3)
    ack = ap.decode_ack(rx.receive(_cmd(8, ack_requested=True), 0.03))
    assert ack.seq == 8 and ack.status == ap.ACK_TORQUE_APPLIED | ap.ACK_SERVOS_COMMANDED
    assert rx.accepted == 2 and rx.refused == 1
    # after its timeout a restarted host's seq 0 is accepted again
    rx.receive(_cmd(0, (0.0, -0.01, 0.0)), 0.5)
    np.testing.assert_allclose(rx.torque(0.5)[1], -0.01, rtol=1e-3)


def test_receiver_refuses_a_bad_packet_with_an_ack():
    rx = AugmentationReceiver()
    bad = bytes(_cmd(9)[:4]) + bytes([0xF0]) + bytes(_cmd(9)[5:])
    ack = ap.decode_ack(rx.receive(bad, 0.0))
    assert ack.seq == 9 and ack.status == ap.ACK_REFUSED
    assert rx.receive(b'\x07junk', 0.0) is None and rx.refused == 2
