"""l1_node's geometric form, alone on a private context, driven sample by sample: it is
chosen when no integrator topic has a publisher, equals the core law fed the same samples,
estimates the payload and publishes it; the PI form is chosen when the integrators are
there."""
from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from sensor_msgs.msg import Imu, JointState

from aerial_manipulator.control.l1_geometric import GeometricL1
from aerial_manipulator.control.l1_geometric_payload import GeometricPayloadEstimator
from aerial_manipulator.model.manipulator import ArmModel, ArmParams
from aerial_manipulator.model.rotation import euler_zyx_to_quat
from aerial_manipulator.runtime import convert as cv
from aerial_manipulator.runtime.common import SENSOR_QOS
from aerial_manipulator.nodes.l1_node import L1Node
from aerial_manipulator.vehicle_config import load_vehicle_config
from nodes_harness import Harness

T0 = 1_000_000_000
DT = 2_000_000
LOCKSTEP = {'diagnostics_period_s': 0.1, 'match_timeout_s': 1.0}
IN = ['imu', 'control/moment', 'control/feedforward_applied', 'arm/joint_states']


def _harness(ros_context):
    h = Harness(ros_context, L1Node, LOCKSTEP,
                listen=[(WrenchStamped, 'control/l1'), (Vector3Stamped, 'l1/payload_mass')])
    h.publisher(Imu, 'imu', qos=SENSOR_QOS)
    h.publisher(WrenchStamped, 'control/moment')
    h.publisher(WrenchStamped, 'control/feedforward_applied')
    h.publisher(JointState, 'arm/joint_states')
    h.connect(IN, ['control/l1'])
    return h


def test_geometric_form_equals_the_core_and_finds_a_25_g_payload(ros_context):
    """Pitch axis J θ̈ = m + u_ff + τ_m + τ_p (exact ZOH at 2 ms), arm held reaching forward
    (−1.2 rad body-relative, 0.05 rad pitch), a full static feedforward applied, 25 g at the
    tip: every u_a equals GeometricL1 fed the same (1e-12 N·m), and after 1.5 s the published
    payload estimate is 25 g within 1 g and 3 of its own 1-σ."""
    cfg = load_vehicle_config()
    core = GeometricL1.from_config(cfg)
    arm = ArmModel(ArmParams.from_config(cfg), 0.0)
    heavy = ArmModel(ArmParams.from_config(cfg), 0.025)
    pitch, body = 0.05, (-1.2, -1.2)
    a = body[0] + pitch
    tau_m = arm.reaction_torque(a, a, 0, 0, 0, 0, gravity_only=True)
    tau_total = heavy.reaction_torque(a, a, 0, 0, 0, 0, gravity_only=True)
    u_ff = -tau_m
    j = 1.6e-3
    h = _harness(ros_context)
    try:
        w, u_a, diffs = 0.0, 0.0, []
        for k in range(750):
            t = T0 + k * DT
            m_geo = -0.027 * w
            m = m_geo + u_a + u_ff                # the commanded moment, augmentation in
            sends = [('control/moment', cv.wrench_msg(t, (0.0, 0.0, 2.6), (0.0, m, 0.0))),
                     ('control/feedforward_applied',
                      cv.wrench_msg(t, (0.0, 0.0, 0.0), (0.0, u_ff, 0.0))),
                     ('arm/joint_states', cv.joint_state_msg(t, body, (0.0, 0.0))),
                     ('imu', cv.imu_msg(t, euler_zyx_to_quat(0.0, pitch, 0.0), (0.0, w, 0.0),
                                        (0.0, 0.0, 9.81)))]
            out = h.step(sends, 'control/l1')
            u_a = out.wrench.torque.y
            diffs.append(core.update(t, (0.0, w, 0.0), (0.0, m - u_ff, 0.0))[1] - u_a)
            w += (m + tau_total) / j * (DT * 1e-9)   # rate only: the angle is held
        assert np.abs(diffs).max() < 1e-12
        assert h.spin_until(lambda: len(h.out['l1/payload_mass']) > 0)
        est = h.out['l1/payload_mass'][-1].vector
        print(f'payload estimate {est.x * 1e3:.2f} g ± {est.y * 1e3:.2f} g, lever {est.z:.3f} m')
        assert est.x == pytest.approx(0.025, abs=0.001)
        assert abs(est.x - 0.025) <= 3.0 * est.y + 1e-4
        d = h.diagnostics()
        assert d['value.form'] == 'geometric' and d['value.mode'] == 'augmenting'
    finally:
        h.close()


def test_pi_form_is_chosen_while_integrators_have_a_publisher(ros_context):
    h = Harness(ros_context, L1Node, {'diagnostics_period_s': 0.1, 'match_timeout_s': 0.0},
                listen=[(WrenchStamped, 'control/l1')])
    try:
        h.publisher(Imu, 'imu', qos=SENSOR_QOS)
        h.publisher(Vector3Stamped, 'control/rate_integral')
        h.connect(['imu', 'control/rate_integral'], ['control/l1'])
        h.step([('imu', cv.imu_msg(T0, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0),
                                   (0.0, 0.0, 9.81)))], 'control/l1')
        assert h.diagnostics()['value.form'] == 'pi'
    finally:
        h.close()


def test_payload_estimator_closed_form_and_moving_arm():
    """ROS-free: d̂ = u_ff + τ_m + m_p g x_tip exactly → m_p exactly; an arm moving faster
    than the threshold empties the window and says so."""
    cfg = load_vehicle_config()
    est = GeometricPayloadEstimator(cfg, window_samples=10)
    arm = ArmModel(ArmParams.from_config(cfg), 0.0)
    th, body = 0.02, (-1.0, -0.8)
    a, b = body[0] + th, body[1] + th
    x_tip = arm.tip_position(a, b)[0]
    u_ff = 0.013
    d = u_ff + arm.reaction_torque(a, b, 0, 0, 0, 0, gravity_only=True) \
        + 0.03 * 9.80665 * x_tip
    for _ in range(10):
        e = est.update(d, body, (0.0, 0.0), th, u_ff)
    assert e.mass_kg == pytest.approx(0.03, rel=1e-9)
    e = est.update(d, body, (0.5, 0.0), th, u_ff)
    assert e.mass_kg is None and 'arm moving' in e.reason


def _publishes(node, topic: str) -> bool:
    name = node.resolve_topic_name(topic)
    return any(p.topic_name == name for p in node.publishers)


@pytest.mark.parametrize('mission, integrators', [('flight_test_geometric', False),
                                                  ('flight_test', True)])
def test_sim_node_publishes_integrators_only_under_the_pi_firmware(ros_context, mission,
                                                                   integrators):
    from rclpy.parameter import Parameter

    from aerial_manipulator.nodes.sim_node import SimNode
    sim = SimNode(context=ros_context, parameter_overrides=[
        Parameter('mission', value=mission), Parameter('real_time_factor', value=0.0),
        Parameter('start_airborne', value=True)])
    try:
        assert _publishes(sim, 'control/rate_integral') is integrators
        assert _publishes(sim, 'control/attitude_integral') is integrators
        assert _publishes(sim, 'control/moment') and _publishes(sim, 'control/attitude_reference')
    finally:
        sim.destroy_node()


@pytest.mark.parametrize('controller, integrators', [('geometric', False), ('pi', True)])
def test_bridge_logs_and_publishes_integrators_only_for_the_pi_controller(
        ros_context, tmp_path, controller, integrators):
    import socket

    from rclpy.parameter import Parameter

    from aerial_manipulator.crazyflie.log_plan import bridge_plan
    from aerial_manipulator.nodes.bridge_node import BridgeNode
    logged = {g.key for b in bridge_plan(controller=controller) for g in b.groups}
    assert ('rate_integral' in logged) is integrators
    assert ('attitude_integral' in logged) is integrators
    assert {'moment', 'gyro', 'attitude_ref', 'app_seq'} <= logged
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:   # nobody answers there
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    node = BridgeNode(context=ros_context, parameter_overrides=[
        Parameter('uri', value=f'udp://127.0.0.1:{port}'),
        Parameter('toc_cache_dir', value=str(tmp_path)),
        Parameter('controller', value=controller)])
    try:
        assert _publishes(node, 'control/rate_integral') is integrators
        assert _publishes(node, 'control/attitude_integral') is integrators
        assert _publishes(node, 'control/attitude_reference')
    finally:
        node.destroy_node()


def test_payload_follower_takes_confident_estimates_at_its_slew_rate():
    """ROS-free: base 0.01 kg, estimate 0.025 ± 0.001 kg at 500 Hz: the modelled payload
    ramps at 0.05 kg/s (0.5 s to the 0.035 kg target, then stays); an estimate with a 1-σ
    above the limit, or none, holds it."""
    from aerial_manipulator.control.l1_geometric_payload import PayloadFollower
    f = PayloadFollower(0.01, max_sigma_kg=0.005, max_rate_kg_s=0.05)
    got = [f.update(k * 0.002, 0.025, 0.001) for k in range(400)]
    assert got[125] == pytest.approx(0.01 + 0.05 * 0.25, abs=1e-12)
    assert got[-1] == pytest.approx(0.035, abs=1e-12)
    assert f.update(0.802, 0.0, 0.006) == pytest.approx(0.035)
    assert f.update(0.804, None, None) == pytest.approx(0.035)


def test_feedforward_node_follows_the_payload_estimate_when_asked(ros_context):
    """feedforward_node with follow_payload_estimate: l1/payload_mass 25 g ± 1 g for 0.6 s
    of stamps moves its modelled payload to 25 g (diagnostics), one with a 1-σ of 20 g is
    counted as not followed."""
    from aerial_manipulator.nodes.feedforward_node import FeedforwardNode
    h = Harness(ros_context, FeedforwardNode,
                {'diagnostics_period_s': 0.1, 'follow_payload_estimate': True})
    try:
        h.publisher(Vector3Stamped, 'l1/payload_mass')
        h.connect(['l1/payload_mass'], [])
        for k in range(300):
            h.step([('l1/payload_mass', cv.vector3_msg(T0 + k * DT, (0.025, 0.001, 0.2)))],
                   None)
        h.step([('l1/payload_mass', cv.vector3_msg(T0 + 300 * DT, (0.0, 0.02, 0.2)))], None)
        assert h.spin_until(lambda: h.node.ff.payload_kg == pytest.approx(0.025), 5.0)
        assert h.spin_until(lambda: h.diagnostics().get(
            'event.payload_estimate_not_followed') == '1', 5.0)
    finally:
        h.close()
