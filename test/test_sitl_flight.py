"""The real firmware (SITL with the vehicle app) flown by ``bridge_node`` and the ground graph
(:func:`sitl_flight.fly_bridge_sitl`: arm, take off from the ground, hover at 1 m): its own
supervisor when the bridge is killed mid-hover. Slow (~40 s). ``-s`` prints the figures::

    .venv/bin/python -m pytest -p no:cacheprovider test/test_sitl_flight.py -s
"""
from __future__ import annotations

import pytest

from aerial_manipulator.sim.config import load_sim_config
from sitl_flight import fly_bridge_sitl
from sitl_support import needs_sitl

pytestmark = [needs_sitl, pytest.mark.slow]


@pytest.mark.filterwarnings('ignore::DeprecationWarning', 'ignore::UserWarning')
def test_bridge_killed_mid_hover_the_firmware_descends_and_stops_its_motors(ros_context,
                                                                             tmp_path):
    """SIGKILL of ``bridge_node`` at hover: no setpoint reaches the firmware any more, and its
    own supervisor (the app's level-and-descend, then the stop) acts on its timeouts, the
    model's 0.5 s and 2 s (``config/sim.yaml`` firmware). Timed from the hub's side at
    every 10 ms ground-truth sample, from the last CRTP packet of the ground."""
    _, facts = fly_bridge_sitl(context=ros_context, out_dir=tmp_path, feedforward='off',
                               l1=False, kill_bridge=True)
    print(f"bridge killed: descent (v_z < -0.1 m/s) after {facts['descent_after_s']:.3f} s, "
          f"motors off after {facts['motors_off_after_s']:.3f} s")
    fw = load_sim_config().firmware
    # lower bounds: the last packet may be an extpose up to a setpoint period (50 ms) after
    # the last setpoint; upper: the firmware's ticks run up to 10 % slow of the wall clock
    # under load (docs/sitl.md), plus for the descent the time to reach 0.1 m/s (< 0.25 s)
    assert fw.setpoint_timeout_s - 0.05 < facts['descent_after_s'] \
        < fw.setpoint_timeout_s * 1.1 + 0.25
    assert fw.motors_off_timeout_s - 0.05 < facts['motors_off_after_s'] \
        < fw.motors_off_timeout_s * 1.1
    assert facts['motors_on_before_off']        # it descended under power, then stopped
