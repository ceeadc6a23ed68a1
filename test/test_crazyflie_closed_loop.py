"""The hardware path closes the loop: compensation through cflib helps as much as via sim_node.

The flight-test mission (hover at 1 m, the arm swung through its range, 25 g unmodelled tip
payload) is flown twice through ``sim_node`` in lockstep (:func:`aerial_manipulator.tools.
graph_run.fly`) and twice through ``bridge_node`` + the virtual Crazyflie in real time
(:func:`crazyflie_flight.fly_bridge`): without augmentation and with feedforward + L1. The
benefit — baseline RMS pitch error over the compensated one — must agree within 20 %.

At the same augmentation rate: the bridge feeds the ground graph from the Crazyflie's log
blocks, at most 100 Hz of vehicle time (cflib's 10 ms floor), so the graph answers 100 times
a second; sim_node feeds it 500 times. The sim_node flights therefore run at
``control_rate_hz`` 100 (:data:`LOG_RATE_HZ`), and what is compared is the transport — CRTP
over UDP through cflib, the bridge, the vehicle app — not the rate. Measured (``-s`` prints
it): sim_node at 100 Hz 5.18 (23.23° / 4.48°; lockstep, the same every run), the bridge
5.08–5.15 on a quiet host, less on a loaded one (the bridge flies in real time: a host that
stalls its processes costs it benefit), so a bridge pair outside the bound
is flown once more and the second must be inside (both printed). At sim_node's 500 Hz the
benefit is 6.4, which the 100 Hz link does not reach.

The bridge path needs what a ground station does and what sim_node gives the estimator:
the vehicle armed through the bridge's ``arm`` service, no thrust-lock zero setpoint to the
(airborne) vehicle, and ``control/feedforward_applied`` (the feedforward inside each logged
moment, from the app packet's sequence number): subtracting the latest feedforward sent
instead — a round trip off — re-opened the u_ff → θ̈̂ → u_ff loop and lost the vehicle. The
virtual Crazyflie runs at 0.5 × real time (the link and the ground processes are real; on a
shared 2-core machine that keeps their stalls short against the vehicle). ~80 s::

    .venv/bin/python -m pytest test/test_crazyflie_closed_loop.py -s
"""
from __future__ import annotations

import pytest

from aerial_manipulator.sim.scenarios import metrics
from aerial_manipulator.harness.graph_run import CONFIGURATIONS, fly
from crazyflie_flight import fly_bridge

BASELINE, COMPENSATED = CONFIGURATIONS[0], CONFIGURATIONS[2]
DURATION_S = 6.0
#: The rate the bridge path's graph runs at: the log blocks' 10 ms period (vehicle time).
LOG_RATE_HZ = 100.0


def _benefit(baseline: dict, compensated: dict) -> float:
    assert not baseline.get('lost') and not compensated.get('lost'), (baseline, compensated)
    return baseline['rms_pitch_error_deg'] / compensated['rms_pitch_error_deg']


def test_compensation_benefit_through_the_bridge_matches_sim_node(ros_context, tmp_path):
    via_sim = {c.name: metrics(fly(c, context=ros_context, out_dir=tmp_path / f'sim{i}',
                                   duration_s=DURATION_S, control_rate_hz=LOG_RATE_HZ)
                               .trajectory)
               for i, c in enumerate((BASELINE, COMPENSATED))}
    sim_benefit = _benefit(via_sim[BASELINE.name], via_sim[COMPENSATED.name])
    assert sim_benefit > 1.5                     # the compensation helps at all
    # The bridge flies in real time on a shared host: the second pair flies only if the first
    # is out of bound or lost control (an answer the host delayed past the firmware's 0.1 s
    # augmentation timeout is not applied); the last pair must be in bound and flown.
    for attempt in range(2):
        via_bridge = {c.name: metrics(fly_bridge(context=ros_context,
                                                 out_dir=tmp_path / f'cf{attempt}{i}',
                                                 feedforward=c.feedforward, l1=c.l1,
                                                 duration_s=DURATION_S, settle_s=0.0))
                      for i, c in enumerate((BASELINE, COMPENSATED))}
        lost = any(m.get('lost') for m in via_bridge.values())
        if lost and attempt == 0:
            print(f'bridge pair {attempt} lost control: {via_bridge}')
            continue
        bridge_benefit = _benefit(via_bridge[BASELINE.name], via_bridge[COMPENSATED.name])
        print(f'benefit (baseline / ff+L1 RMS pitch error): sim_node at {LOG_RATE_HZ:.0f} Hz '
              f'{sim_benefit:.2f} '
              f'({via_sim[BASELINE.name]["rms_pitch_error_deg"]:.2f} / '
              f'{via_sim[COMPENSATED.name]["rms_pitch_error_deg"]:.2f} deg), bridge '
              f'{bridge_benefit:.2f} ({via_bridge[BASELINE.name]["rms_pitch_error_deg"]:.2f} '
              f'/ {via_bridge[COMPENSATED.name]["rms_pitch_error_deg"]:.2f} deg)')
        if bridge_benefit == pytest.approx(sim_benefit, rel=0.2):
            break
    assert bridge_benefit == pytest.approx(sim_benefit, rel=0.2)
