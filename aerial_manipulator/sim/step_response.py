"""Fig. 5.1: step responses of the PI baseline's rate and attitude loops, flown in the simulator.

* **Attitude loop**: hovering with the arm hanging, the pitch reference steps by
  ``step_rad`` (altitude hold keeps the height); the response is the true pitch.
* **Rate loop**: the PI baseline has no rate-setpoint input, so the attitude reference is
  driven every 2 ms such that the attitude loop's output equals the step:
  with ``q_c = k_P2 (θ_c − θ̂) + k_I2 x_I2``, choose ``θ_c = θ̂ + (q_step − k_I2 x_I2)/k_P2``
  (θ̂ and x_I2 read from the firmware). The response is the true pitch rate. This is the
  rate CAS's own step response (the commanded q_c *is* the step).

Both at zero radio latency (the thesis' simulation), arm hanging (no manipulator torque).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerial_manipulator.sim.simulator import Simulator


@dataclass
class StepResponse:
    """t (s) from the step, reference and response (rad or rad/s), both loops."""

    t: np.ndarray
    attitude_ref: np.ndarray
    attitude: np.ndarray
    t_rate: np.ndarray
    rate_ref: np.ndarray
    rate: np.ndarray


def _sim(vcfg, scfg, seed: int) -> Simulator:
    from aerial_manipulator.sim.scenarios import _as_mapping
    from aerial_manipulator.sim.config import sim_config_from_mapping
    from aerial_manipulator.vehicle_config import merge as _merge
    s = sim_config_from_mapping(_merge(_as_mapping(scfg), {'radio': {'latency_s': 0.0},
                                                            'firmware': {'controller': 'pi'}}))
    sim = Simulator(vcfg, s, seed=seed)
    sim.reset(airborne=True)
    return sim


def baseline_step_responses(vcfg, scfg, *, step_rad: float = math.radians(5.0),
                            rate_step_rad_s: float = 0.5, duration_s: float = 2.5,
                            rate_duration_s: float = 1.0, seed: int = 0) -> StepResponse:
    """Fly both steps (see module doc) and return them sampled at 500 Hz. The rate step
    is kept short (the vehicle turns at q_step the whole time)."""
    n = round(duration_s / 0.002)
    sim = _sim(vcfg, scfg, seed)
    att = []
    for _ in range(n):
        sim.set_attitude_setpoint((0.0, step_rad, 0.0), 1.0, sim.time_s)
        sim.step(2)
        att.append(_pitch(sim))
    sim = _sim(vcfg, scfg, seed)
    k_p2, k_i2 = vcfg.baseline_pi.k_p2[1], vcfg.baseline_pi.k_i2[1]
    rate = []
    n_rate = round(rate_duration_s / 0.002)
    for _ in range(n_rate):
        fw = sim.firmware
        pitch_est = fw.mahony.euler()[1]
        x_i2 = float(fw.pi.attitude_integral[1])
        ref = pitch_est + (rate_step_rad_s - k_i2 * x_i2) / k_p2
        sim.set_attitude_setpoint((0.0, ref, 0.0), 1.0, sim.time_s)
        sim.step(2)
        rate.append(sim.ground_truth().body_rates[1])
    t = np.arange(1, n + 1) * 0.002
    t_rate = np.arange(1, n_rate + 1) * 0.002
    return StepResponse(t, np.full(n, step_rad), np.array(att), t_rate,
                        np.full(n_rate, rate_step_rad_s), np.array(rate))


def _pitch(sim) -> float:
    x, y, z, w = sim.ground_truth().quaternion
    return math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
