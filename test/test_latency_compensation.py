"""Latency compensation of the feedforward: the torque of the servo state h ahead."""
from __future__ import annotations

import math

import pytest

from aerial_manipulator.control.feedforward import TorqueFeedforward
from aerial_manipulator.control.latency import PredictedFeedforward
from aerial_manipulator.errors import InputError
from aerial_manipulator.vehicle_config import load_vehicle_config

CFG = load_vehicle_config()
DT = 0.002


def _run(ff, n: int, command) -> list:
    return [ff.update(command, 0.02, 0.1, 0.0, DT) for _ in range(n)]


@pytest.mark.parametrize('mode', ['full', 'static'])
def test_prediction_is_the_plain_feedforward_h_later(mode):
    """Command held: u_ff predicted at t equals the plain u_ff at t + h, sample for sample."""
    h = 0.02
    lag = int(round(h / DT))
    cmd = (-math.pi / 2, -math.pi / 2)          # a step: the arm swings for ~0.3 s
    pred = _run(PredictedFeedforward(TorqueFeedforward(CFG, mode=mode), horizon_s=h), 200, cmd)
    plain = _run(TorqueFeedforward(CFG, mode=mode), 200, cmd)
    for k in range(200 - lag):
        assert pred[k].torque_nm == pytest.approx(plain[k + lag].torque_nm, abs=1e-12)
        assert pred[k].body_angles == pytest.approx(plain[k].body_angles, abs=1e-15)
    # and it is not the plain one: during the swing the two differ by a visible torque
    assert max(abs(p.torque_nm - q.torque_nm) for p, q in zip(pred, plain)) > 0.003


def test_zero_horizon_is_the_plain_feedforward():
    cmd = (0.8, -0.4)
    pred = _run(PredictedFeedforward(TorqueFeedforward(CFG), horizon_s=0.0), 50, cmd)
    plain = _run(TorqueFeedforward(CFG), 50, cmd)
    assert [p.torque_nm for p in pred] == [q.torque_nm for q in plain]


def test_mode_and_payload_reach_both_estimates():
    ff = PredictedFeedforward(TorqueFeedforward(CFG), horizon_s=0.01)
    ff.set_mode('off')
    assert _run(ff, 5, (1.0, 1.0))[-1].torque_nm == 0.0
    ff.set_payload(0.05)
    assert ff.ahead.payload_kg == ff.payload_kg == 0.05
    assert ff.mode == ff.ahead.mode == 'off'


@pytest.mark.parametrize('h', [-0.001, 0.5, math.nan])
def test_bad_horizon_is_refused(h):
    with pytest.raises(InputError, match='horizon_s'):
        PredictedFeedforward(TorqueFeedforward(CFG), horizon_s=h)
