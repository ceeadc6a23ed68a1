"""Link-latency compensation of the torque feedforward: evaluate it where the arm will be.

When the feedforward runs on a ground station, the torque it computes from the sample at t
reaches the vehicle's mixer at t + h, h the loop's latency (downlink of the sample, the
computation, uplink of the torque, the radio). Meanwhile the arm kept moving toward its
command: the torque of the arm's state at t is h late. The servo law of thesis 2.2.1 is a
deterministic model of that motion, so the state at t + h is predictable from the state at t
and the command, which the ground station knows — that is all this module does:

.. math::

    (\\hat\\alpha, \\hat\\beta, \\dot{\\hat\\alpha}, \\dot{\\hat\\beta})(t + h) =
    \\Phi_{servo}\\big(h;\\ \\text{state}(t),\\ \\text{command}(t)\\big)

(the servo estimator integrated over h with the command held), and u_ff(t) is evaluated
(eq. 3.3) at that predicted servo state. The vehicle's pitch terms (θ, θ̇, θ̈) are held at
their values at t: the airframe's motion over a few ms is what the onboard loop and the
augmentation are fighting, not a known input, and extrapolating a noisy θ̈ would feed its noise
into the torque.

h is the measured loop latency (e.g. sim_node's ``latency_s`` round trip plus the radio's
one-way latency), in s; h = 0 is exactly the uncompensated feedforward.
"""
from __future__ import annotations

import copy

from aerial_manipulator.checks import finite_scalar
from aerial_manipulator.control.feedforward import FeedforwardOutput, TorqueFeedforward
from aerial_manipulator.errors import InputError

#: Longest horizon accepted, s: beyond it the held-command prediction means little.
MAX_HORIZON_S = 0.2


class PredictedFeedforward:
    """Wraps a :class:`TorqueFeedforward` so that its torque is evaluated ``horizon_s`` ahead.

    Same interface as the wrapped feedforward, so a node can swap one for the other:
    ``update`` (below); every ``set_*`` method (mode, payload, gravity reference, …) applies
    to both the estimate and its look-ahead copy; any other attribute is the wrapped one's.

    Parameters
    ----------
    inner : TorqueFeedforward
        The feedforward as the node built it (its configuration is kept).
    horizon_s : float, keyword-only
        Prediction horizon h, s, in [0, :data:`MAX_HORIZON_S`].
    """

    def __init__(self, inner: TorqueFeedforward, *, horizon_s: float) -> None:
        self.now = inner
        self.ahead = copy.deepcopy(inner)
        self.set_horizon(horizon_s)
        self.ahead_output: FeedforwardOutput | None = None

    def set_horizon(self, horizon_s: float) -> None:
        """Change h, s."""
        h = finite_scalar('horizon_s', horizon_s)
        if not 0.0 <= h <= MAX_HORIZON_S:
            raise InputError(f'horizon_s must be in [0, {MAX_HORIZON_S}] s, got {h!r}')
        self.horizon_s = h

    def __getattr__(self, name: str):
        if name in ('now', 'ahead'):       # not yet set: during construction / unpickling
            raise AttributeError(name)
        if name.startswith('set_'):
            def both(*args, **kw):
                getattr(self.now, name)(*args, **kw)
                getattr(self.ahead, name)(*args, **kw)
            return both
        return getattr(self.now, name)

    def reset(self, angles=None, rates=None) -> None:
        self.now.reset(angles, rates)
        self.ahead.reset(angles, rates)
        self.ahead_output = None

    def update(self, arm_command, pitch: float, pitch_rate: float, pitch_accel: float,
               dt: float, **kw) -> FeedforwardOutput:
        """Advance the estimate to the sample time; u_ff of the servo state h ahead.

        Returns the estimate at the sample time (angles, rates, accelerations, joint torques:
        what ``arm/joint_states`` reports) with ``torque_nm`` replaced by the feedforward of
        the predicted state; that prediction is ``ahead_output``. Arguments (and keyword
        options such as ``specific_force``) as :meth:`TorqueFeedforward.update`.
        """
        out = self.now.update(arm_command, pitch, pitch_rate, pitch_accel, dt, **kw)
        if self.horizon_s == 0.0:
            self.ahead_output = out
            return out
        self.ahead.reset(out.body_angles, out.body_rates)
        self.ahead_output = self.ahead.update(arm_command, pitch, pitch_rate, pitch_accel,
                                              self.horizon_s, **kw)
        return out._replace(torque_nm=self.ahead_output.torque_nm)
