"""The real firmware (SITL with the vehicle app) flown by ``bridge_node`` and the ground graph
(:func:`sitl_flight.fly_bridge_sitl`: arm, take off from the ground, hover at 1 m): its own
supervisor when the bridge is killed mid-hover. Slow (~40 s). ``-s`` prints the figures::

    .venv/bin/python -m pytest -p no:cacheprovider test/test_sitl_flight.py -s
"""
from __future__ import annotations

import pytest

from aerial_manipulator.harness.procs import ProcessError
from aerial_manipulator.sim.config import load_sim_config
from sitl_flight import LAST_FACTS, fly_bridge_sitl
from sitl_support import needs_sitl

pytestmark = [needs_sitl, pytest.mark.slow]


@pytest.mark.filterwarnings('ignore::DeprecationWarning', 'ignore::UserWarning')
def test_bridge_killed_mid_hover_the_firmware_descends_and_stops_its_motors(ros_context,
                                                                             tmp_path):
    """SIGKILL of ``bridge_node`` at hover: no setpoint reaches the firmware any more, and its
    own supervisor (the app's level-and-descend, then the stop) acts on its timeouts, the
    model's 0.5 s and 2 s (``config/sim.yaml`` firmware). Timed from the hub's side at
    every 10 ms ground-truth sample, from the last CRTP packet of the ground. On a loaded
    host the ground graph's odometry can stall during the take-off (docs/sitl.md) and the
    bridge's failsafe keeps the vehicle down: that flight is flown once more."""
    for attempt in range(2):        # a second flight only if the first never reached hover
        try:
            _, facts = fly_bridge_sitl(context=ros_context, out_dir=tmp_path / str(attempt),
                                       feedforward='off', l1=False, kill_bridge=True)
            break
        except ProcessError as exc:
            if attempt or 'take-off' not in str(exc):
                raise
            print(f'no hover on the first flight ({exc}); trace {LAST_FACTS.get("trace")}')
    print(f"bridge killed: descent (v_z < -0.1 m/s) after {facts['descent_after_s']:.3f} s, "
          f"motors off after {facts['motors_off_after_s']:.3f} s")
    assert facts['z_at_kill_m'] > 0.8, facts       # hovering (not in a failsafe landing)
    fw = load_sim_config().firmware
    # lower bounds: the last packet may be an extpose up to a setpoint period (50 ms) after
    # the last setpoint. Upper: the firmware's ticks are the hub's steps (docs/sitl.md), so
    # its timeouts are simulation time, as the truth's stamps; the last setpoint may wait in
    # the firmware's socket queue behind the sensor stream (the link patch: + 0.1 s), and for
    # the descent the time to reach 0.1 m/s (+ 0.25 s)
    stretch, queue_s = 1.0, 0.1
    assert fw.setpoint_timeout_s - 0.05 < facts['descent_after_s'] \
        < fw.setpoint_timeout_s * stretch + queue_s + 0.25
    assert fw.motors_off_timeout_s - 0.05 < facts['motors_off_after_s'] \
        < fw.motors_off_timeout_s * stretch + queue_s
    assert facts['motors_on_before_off']        # it descended under power, then stopped
