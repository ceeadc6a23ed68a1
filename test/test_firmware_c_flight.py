"""The simulator flying the vehicle app's compiled C law (``firmware_impl: c``).

Bound: the thesis table of the main job's scenario with ``c`` equals ``python`` to 1e-4
relative (+ 1e-6 absolute). Measured (``firmware_impl`` c vs python, 6 s flight test, all three
configurations): the largest difference 1.2e-6 relative (steady pitch error with feedforward);
float32 rounding in the law accumulates no further through the closed loop because the loop
is stable. A wrong gain or schedule moves these metrics by 1e-2 and more.
"""
from __future__ import annotations

import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from aerial_manipulator.nodes.mission import flight_test_scenario
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.firmware_c import CFirmware
from aerial_manipulator.sim.scenarios import metrics, run_scenario
from aerial_manipulator.vehicle_config import load_vehicle_config

REL, ABS = 1e-4, 1e-6


@pytest.mark.parametrize('ff,l1', [('off', False), ('full', False), ('full', True)])
def test_main_job_scenario_table_with_c_equals_python(ff, l1):
    v, s = load_vehicle_config(), load_sim_config()
    sc = flight_test_scenario(feedforward=ff, l1=l1)
    py = metrics(run_scenario(v, s, sc))
    c = metrics(run_scenario(v, s, sc, firmware_impl='c'))
    assert not py['lost'] and not c['lost']
    for key, value in py.items():
        assert c[key] == pytest.approx(value, rel=REL, abs=ABS), (sc.name, key)


def _fly_sim_node(ctx, impl: str, ticks: int):
    from aerial_manipulator.nodes.sim_node import SimNode
    node = SimNode(context=ctx, parameter_overrides=[
        Parameter('firmware_impl', value=impl), Parameter('mission', value='flight_test'),
        Parameter('start_airborne', value=True), Parameter('real_time_factor', value=0.0)])
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        end = time.monotonic() + 120.0
        while node.tick < ticks:
            assert time.monotonic() < end, 'sim_node did not reach the tick'
            ex.spin_once(timeout_sec=0.01)
        return type(node.sim.firmware), node.sim.time_s, node.sim.ground_truth()
    finally:
        ex.shutdown()
        node.destroy_node()


def test_sim_node_flies_the_c_law_as_the_python_one(ros_context):
    """sim_node's firmware_impl param: with c its simulator runs CFirmware, and 1 s of the
    mission (baseline, no other node) ends in the same state as with python."""
    kind_c, t_c, truth_c = _fly_sim_node(ros_context, 'c', 500)
    kind_py, t_py, truth_py = _fly_sim_node(ros_context, 'python', 500)
    assert kind_c is CFirmware and kind_py is not CFirmware
    assert t_c == t_py
    assert truth_c.position == pytest.approx(truth_py.position, rel=REL, abs=ABS)
    assert truth_c.quaternion == pytest.approx(truth_py.quaternion, rel=REL, abs=ABS)


def test_sim_node_refuses_an_unknown_firmware_impl(ros_context):
    from aerial_manipulator.nodes.sim_node import SimNode
    with pytest.raises(Exception, match='firmware_impl'):
        SimNode(context=ros_context, parameter_overrides=[
            Parameter('firmware_impl', value='rust')])


def test_the_virtual_crazyflie_backend_takes_packets_through_the_c_receiver():
    """Behind the virtual Crazyflie, firmware_impl c: the app channel's bytes go to the C
    receiver (acks, torque into the C law, servos), and amapp.timeoutMs reaches it."""
    from aerial_manipulator.crazyflie import appchannel_packet as ap
    from aerial_manipulator.crazyflie.sim_backend import SimBackend
    from aerial_manipulator.crazyflie.vehicle_app_c import CAugmentationReceiver
    from aerial_manipulator.sim.simulator import Simulator
    sim = Simulator(load_vehicle_config(), load_sim_config(), firmware_impl='c')
    sim.reset(airborne=True, position=(0.0, 0.0, 1.0))
    backend = SimBackend(sim)
    assert isinstance(backend.app, CAugmentationReceiver)
    cmd = ap.AugmentationCommand(3, (0.0, 0.02, 0.0), (0.3, -0.3), ack_requested=True)
    ack = ap.decode_ack(backend.app_packet(ap.encode_command(cmd)))
    assert ack.seq == 3 and ack.status & ap.ACK_TORQUE_APPLIED
    backend.advance(sim.time_s + 0.02)
    assert sim.firmware.augmentation[1] == pytest.approx(0.02, rel=1e-3)
    index = [v.name for v in backend.param_variables].index('timeoutMs')
    backend.set_param(index, 40)
    assert backend.app.timeout_s == pytest.approx(0.04)
