"""``feedforward_node`` with link-latency compensation (``latency_compensation_s``).

The feedforward node of :mod:`aerial_manipulator.nodes.feedforward_node`, unchanged, with
one parameter more: ``latency_compensation_s`` (s, default 0 = the plain node), the horizon h
of :class:`aerial_manipulator.control.latency.PredictedFeedforward` — u_ff stamped t is the
feedforward of the servo state at t + h, h the measured latency from the vehicle's sample to
its torque reaching the mixer. Run as ``python -m aerial_manipulator.harness.link_feedforward
--ros-args ...`` (node name ``feedforward_node``, so its section of config/graph.yaml
applies); the link benchmark and the two-host tests start it for compensated runs.

It exists until ``feedforward_node`` itself declares the parameter (proposed to its owner:
``self.ff = PredictedFeedforward(self.ff, horizon_s=p.latency_compensation_s)`` at the end
of ``__init__`` and ``self.ff.set_horizon(...)`` in ``on_params_changed``).
"""
from __future__ import annotations

from dataclasses import dataclass

from aerial_manipulator.control.latency import MAX_HORIZON_S, PredictedFeedforward
from aerial_manipulator.runtime.common import main_for
from aerial_manipulator.nodes.feedforward_node import FeedforwardNode, FeedforwardParams
from aerial_manipulator.runtime.params import param


@dataclass(frozen=True)
class LinkFeedforwardParams(FeedforwardParams):
    latency_compensation_s: float = param(
        0.0, 'Evaluate u_ff at the servo state this far ahead (the measured loop latency), s; '
        '0 = no compensation.', lo=0.0, hi=MAX_HORIZON_S)


class LinkFeedforwardNode(FeedforwardNode):
    """FeedforwardNode over :class:`PredictedFeedforward` (see the module doc)."""

    PARAMS = LinkFeedforwardParams

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        p = self.params
        self.ff = PredictedFeedforward(self.ff, horizon_s=p.latency_compensation_s)
        self.diag.values['latency_compensation_s'] = f'{p.latency_compensation_s:.4f}'

    def on_params_changed(self, new: LinkFeedforwardParams) -> None:
        super().on_params_changed(new)
        self.ff.set_horizon(new.latency_compensation_s)
        self.diag.values['latency_compensation_s'] = f'{new.latency_compensation_s:.4f}'


main = main_for(LinkFeedforwardNode, 'feedforward_node')

if __name__ == '__main__':
    main()
