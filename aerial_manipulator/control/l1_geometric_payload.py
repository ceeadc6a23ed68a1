"""Payload mass from the geometric L1's pitch estimate d̂_θ and the arm pose (beyond the thesis).

In the geometric form (:mod:`.l1_geometric`) the predictor's input is the applied moment
*without* the feedforward, so its matched estimate is everything else about +y_B:

    d̂_θ ≈ σ_θ = u_ff + τ_m + τ_p

(u_ff the feedforward the vehicle applied, τ_m the arm's reaction, τ_p the payload's; the
conventions of :mod:`aerial_manipulator.model.manipulator`: inertial angles, θ > 0 nose
down). With the arm still, τ_m is its static gravity reaction, known from the arm model with
the modelled payload, so the known part u_ff + τ_m,static is taken off and
:class:`~aerial_manipulator.control.l1.PayloadEstimator` fits the rest,
τ_p = m_p g x_tip, over its window. Because u_ff is subtracted *as applied*, a feedforward
that follows this estimate (it then cancels τ_p itself, and d̂_θ falls to the residual) leaves
the estimate where it was: no loop between the two.

Samples are taken only while both estimated servo rates are below ``max_arm_rate_rad_s``; an
arm in motion empties the window (its inertial torques are not in the static model), so the
estimate is defined a window after the arm comes to rest.
"""
from __future__ import annotations

from aerial_manipulator.checks import finite_scalar, positive_scalar
from aerial_manipulator.control.l1 import PayloadEstimate, PayloadEstimator
from aerial_manipulator.model.manipulator import ArmModel, ArmParams


class GeometricPayloadEstimator:
    """m_p (kg) and its 1-σ (kg) from d̂_θ (N·m), the arm's estimated body-relative angles
    and rates (rad, rad/s), the pitch (rad) and the applied feedforward (N·m); module doc."""

    def __init__(self, cfg, *, window_samples: int = 250, max_arm_rate_rad_s: float = 0.2,
                 min_lever_arm_m: float = 0.03) -> None:
        self.fit = PayloadEstimator.from_config(cfg, window_samples=window_samples,
                                                min_lever_arm_m=min_lever_arm_m)
        self.arm = ArmModel(ArmParams.from_config(cfg), cfg.manipulator.modelled_payload_kg)
        self.max_arm_rate = positive_scalar('max_arm_rate_rad_s', max_arm_rate_rad_s)
        self.last = PayloadEstimate(None, None, 'no sample yet')
        self.lever_arm_m = 0.0      # x_tip of the last sample taken, m (> 0 forward)

    def reset(self) -> None:
        """Empty the window."""
        self.fit.reset()
        self.last = PayloadEstimate(None, None, 'no sample yet')

    def update(self, d_hat_pitch_nm: float, arm_angles, arm_rates, pitch_rad: float,
               feedforward_nm: float) -> PayloadEstimate:
        """One sample; returns the estimate (None with the reason while undefined)."""
        r0, r1 = (finite_scalar('arm_rates[0]', arm_rates[0]),
                  finite_scalar('arm_rates[1]', arm_rates[1]))
        if max(abs(r0), abs(r1)) > self.max_arm_rate:
            self.fit.reset()
            self.last = PayloadEstimate(None, None, f'arm moving ({max(abs(r0), abs(r1)):.2f}'
                                        f' rad/s > {self.max_arm_rate:.2f})')
            return self.last
        th = finite_scalar('pitch_rad', pitch_rad)
        a = finite_scalar('arm_angles[0]', arm_angles[0]) + th
        b = finite_scalar('arm_angles[1]', arm_angles[1]) + th
        known = (finite_scalar('feedforward_nm', feedforward_nm)
                 + self.arm.reaction_torque(a, b, 0.0, 0.0, 0.0, 0.0, gravity_only=True))
        self.lever_arm_m = self.arm.tip_position(a, b)[0]
        self.last = self.fit.update(d_hat_pitch_nm, a, b, known_torque_nm=known)
        return self.last


class PayloadFollower:
    """The payload a feedforward models when it follows the estimate: ``base_kg`` + m̂_p,
    taken only while the 1-σ is at most ``max_sigma_kg``, and moved towards it at no more than
    ``max_rate_kg_s`` (kg/s). Why the slew limit: the moment the feedforward takes the payload
    over, the L1's d̂ (measured beyond the applied feedforward) drops by the same torque, but
    its u_a decays only as fast as C(s) (1/ω = 50 ms); a step would count the payload twice
    for that long. Ramping over ≫ 1/ω (25 g in 0.5 s at the default) hands it over smoothly.
    """

    def __init__(self, base_kg: float, *, max_sigma_kg: float = 0.005,
                 max_rate_kg_s: float = 0.05) -> None:
        self.base_kg = float(base_kg)
        self.max_sigma_kg = positive_scalar('max_sigma_kg', max_sigma_kg)
        self.max_rate = positive_scalar('max_rate_kg_s', max_rate_kg_s)
        self.modelled_kg = self.base_kg
        self._t: float | None = None

    def update(self, t_s: float, mass_kg: float | None, sigma_kg: float | None) -> float:
        """The payload to model at ``t_s`` (s) given this estimate (kg, kg; None: none)."""
        t = finite_scalar('t_s', t_s)
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        if mass_kg is None or sigma_kg is None or not 0.0 <= sigma_kg <= self.max_sigma_kg:
            return self.modelled_kg
        target = max(0.0, self.base_kg + finite_scalar('mass_kg', mass_kg))
        step = self.max_rate * dt
        self.modelled_kg += min(max(target - self.modelled_kg, -step), step)
        return self.modelled_kg
