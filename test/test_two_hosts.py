"""Two test hosts in network namespaces: DDS across the veth, the relay, the split closed loop.

Every test makes its own namespaces (:class:`aerial_manipulator.harness.netns.TestHosts`, names
with this process' id), addresses only 10.231.N.1/.2 inside them, and deletes them afterwards.
Skipped, with the reason, where the machine does not allow network namespaces.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from aerial_manipulator.harness import netns

REASON = netns.unavailable_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=f'network namespaces: {REASON}')
PY = sys.executable
MSG_BYTES = 20   # the probe's payload ("<seq> <time>") is at least this long


def _talk_listen(hosts, env_a, env_b, *, count: int, timeout_s: float) -> dict:
    hosts.popen('a', [PY, '-m', 'aerial_manipulator.harness.netns', 'talk', 'chatter', '50'],
                env=env_a, stderr=subprocess.DEVNULL)
    res = hosts.run('b', [PY, '-m', 'aerial_manipulator.harness.netns', 'listen', 'chatter',
                          str(count), str(timeout_s)], env=env_b, timeout_s=timeout_s + 30)
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize('discovery', netns.DISCOVERY)
def test_dds_talks_across_the_veth(discovery, ros_domain):
    """rclpy talker on host a, listener on host b: discovered and delivered over the veth."""
    with netns.TestHosts() as h:
        assert h.udp_round_trip_s() > 0.0
        envs = [netns.dds_env(os.environ, discovery=discovery, peer=peer.address,
                              server=h.a.address, domain_id=ros_domain)
                for peer in (h.b, h.a)]
        if discovery == 'discovery_server':
            h.popen('a', [os.path.join(os.path.dirname(PY), 'fast-discovery-server'), '-i', '0',
                          '-l', h.a.address, '-p', '11811'], stdout=subprocess.DEVNULL)
        before = h.b.interface_counters()
        got = _talk_listen(h, envs[0], envs[1], count=40, timeout_s=20.0)
        after = h.b.interface_counters()
    assert got['received'] == 40
    # The data came over the link (not shared memory): b's interface took at least the payloads.
    assert after['rx_bytes'] - before['rx_bytes'] > 40 * MSG_BYTES
    assert after['rx_packets'] - before['rx_packets'] >= 40


def test_static_peers_at_the_wrong_address_discover_nothing(ros_domain):
    """The negative control: with multicast off, a peer list without the talker finds nobody."""
    with netns.TestHosts() as h:
        wrong = h.b.address.rsplit('.', 1)[0] + '.3'   # in the subnet, no host there
        env_a = netns.dds_env(os.environ, discovery='static_peers', peer=wrong,
                              domain_id=ros_domain)
        env_b = netns.dds_env(os.environ, discovery='static_peers', peer=wrong,
                              domain_id=ros_domain)
        got = _talk_listen(h, env_a, env_b, count=1, timeout_s=4.0)
    assert got['received'] == 0


def test_relay_delays_in_order_and_drops_at_the_set_rate(tmp_path):
    """UDP through the link relay: 8 ms ± 3 ms, 10 % loss — delay, order and loss as set."""
    stats = tmp_path / 'relay.json'
    n, loss = 600, 0.10
    with netns.TestHosts(relayed=True) as h:
        h.start_relay(delay_ms=8.0, jitter_ms=3.0, loss=loss, seed=3, stats_path=stats)
        h.udp_round_trip_s(timeout_s=5.0)    # ARP resolved before the burst
        got = h.udp_burst(n=n, spacing_s=0.002)
        time.sleep(0.7)                       # one more stats write
        relay = json.loads(stats.read_text())
    seqs = [q for q, _ in got]
    assert seqs == sorted(seqs)                       # in order
    delays = np.array([d for _, d in got])
    assert delays.min() >= 0.005                      # never earlier than delay − jitter
    sigma = np.sqrt(n * loss * (1 - loss))
    assert abs((n - len(got)) - n * loss) < 4 * sigma
    ab = relay['la->lb']
    assert ab['dropped'] >= n - len(got) - 2          # what b missed, the relay dropped
    # Each frame waits delay + U(−3, 3) ms, or behind the one ahead: in [5, 11] ms, mean ≥ 8.
    assert 7.5 <= ab['mean_added_delay_ms'] <= 11.0


def test_dds_latency_through_the_relay_is_the_added_delay(tmp_path, ros_domain):
    """DDS through the relay at 10 ms: every sample crossed it (latency ≥ the delay)."""
    stats = tmp_path / 'relay.json'
    with netns.TestHosts(relayed=True) as h:
        h.start_relay(delay_ms=10.0, stats_path=stats)
        env = netns.dds_env(os.environ, discovery='subnet', domain_id=ros_domain)
        got = _talk_listen(h, env, env, count=40, timeout_s=20.0)
        time.sleep(0.7)
        relay = json.loads(stats.read_text())
    assert got['received'] == 40
    assert got['latency_median_s'] >= 0.010
    assert relay['la->lb']['forwarded'] >= 40 and relay['la->lb']['dropped'] == 0
    assert relay['la->lb']['mean_added_delay_ms'] == pytest.approx(10.0, abs=1e-6)


# ---------------------------------------------------------------------- the split closed loop
def _headless(feedforward: str):
    """The mission headless, its in-process graph given the arm command of each tick's own
    time, as feedforward_node gets it in lockstep (sim_node publishes the command of t
    before the samples of t); run_scenario's graph takes the one of the tick before (2 ms)."""
    from aerial_manipulator.sim.graph import InProcessGraph
    from aerial_manipulator.sim.mission import flight_test_scenario
    from aerial_manipulator.sim.config import default_sim_config_path, load_sim_config
    from aerial_manipulator.sim.scenarios import run_scenario
    from aerial_manipulator.vehicle_config import load_vehicle_config
    sc = flight_test_scenario(duration_s=4.0, feedforward=feedforward, payload_kg=0.0)

    class CommandAtTick(InProcessGraph):
        def process(self, sim, out, arm_command) -> None:
            super().process(sim, out, sc.arm(sim.time_s))
    return run_scenario(load_vehicle_config(), load_sim_config(default_sim_config_path()), sc,
                        graph_factory=CommandAtTick)


@pytest.fixture(scope='module')
def split_runs(tmp_path_factory):
    """Baseline and static feedforward, sim_node on host a, the ground on host b (lockstep).

    The two runs fly at the same time, each on its own DDS domain across the same veth: most
    of a run is process start-up and discovery, and in lockstep with a 10 s wait per tick a
    loaded machine slows a run rather than changing it (each test asserts no tick timed
    out)."""
    from concurrent.futures import ThreadPoolExecutor

    from domain_coordinator import domain_id

    from aerial_manipulator.harness.split_flight import SplitFlight, fly_split

    def fly(h, ff: str, did: int, d) -> dict:
        env = netns.dds_env(os.environ, discovery='subnet', domain_id=did)
        f = SplitFlight(feedforward=ff, l1=False, mission='flight_test', payload_kg=0.0,
                        stop_s=1.6, lockstep_timeout_s=10.0)
        res = fly_split(h, f, env_a=env, env_b=env, out_dir=d)
        run = dict(np.load(d / 'trajectory.npz'))
        run['timeouts'] = int(res['sim_diagnostics'].get('value.lockstep.timeouts', -1))
        return run

    with domain_id() as d_off, domain_id() as d_static, netns.TestHosts() as h, \
            ThreadPoolExecutor(2) as pool:
        runs = {ff: pool.submit(fly, h, ff, did, tmp_path_factory.mktemp(ff))
                for ff, did in (('off', d_off), ('static', d_static))}
        return {ff: run.result() for ff, run in runs.items()}


@pytest.mark.parametrize('ff', ['off', 'static'])
def test_split_loop_is_the_single_host_loop(split_runs, ff):
    """Lockstep across the veth reproduces the headless run of the same mission: the
    attitude at every row, the feedforward at every row whose answer the recorder received.
    A recorder starved on a loaded host can lose answers the vehicle got (the writer keeps
    10 samples; the attitude shows the vehicle got them): 159 of 159 came in on a quiet
    host, 143 of 159 on a loaded one; at least 100 rows' feedforward must be compared."""
    d, ref = split_runs[ff], _headless(ff)
    assert d['timeouts'] == 0          # every tick waited for its answers
    by_stamp = {int(round(t * 100)): i for i, t in enumerate(ref.t)}
    rows = [(j, by_stamp[int(round(t * 100))]) for j, t in enumerate(d['t'])
            if int(round(t * 100)) in by_stamp]
    # The run stops at stop_s: the very last sample's answer can be cut off by the stop
    # (u_ff 0 at the final row only), so it is not compared.
    rows = rows[:-1]
    assert len(rows) >= 150
    j, i = np.array(rows).T
    np.testing.assert_allclose(d['rpy'][j], ref.rpy[i], atol=1e-9)
    received = d['u_ff_received'][j]
    print(f'{ff}: {int(received.sum())} of {len(j)} feedforward answers recorded')
    assert received.sum() >= 100
    np.testing.assert_allclose(d['u_ff'][j[received]], ref.u_ff[i[received]], atol=1e-9)


def test_split_loop_keeps_the_compensation_benefit(split_runs):
    def rms_pitch_error(d):
        e = d['rpy'][:, 1] - d['rpy_ref'][:, 1]
        return float(np.sqrt(np.mean(e[d['t'] <= 1.6] ** 2)))
    base, comp = rms_pitch_error(split_runs['off']), rms_pitch_error(split_runs['static'])
    assert comp < 0.7 * base


def test_degraded_link_smoke(tmp_path):
    """A short paced run of the degradation study: 5 ± 2 ms (sim time), 2 % loss, r = 0.25."""
    from domain_coordinator import domain_id

    from aerial_manipulator.bench.link import run_point
    from aerial_manipulator.harness.split_flight import SplitFlight
    r = 0.25
    f = SplitFlight(feedforward='static', l1=False, mission='flight_test', payload_kg=0.0,
                    stop_s=1.2, real_time_factor=r)
    with domain_id() as did, netns.TestHosts(relayed=True) as h:
        res = run_point(h, f, delay_ms=5.0, jitter_ms=2.0, loss=0.02, domain_id=did,
                        out_dir=tmp_path)
    assert not res['crashed'] and res['sim_s'] >= 1.19
    assert res['metrics'] is not None and np.isfinite(res['metrics']['rms_pitch_error_deg'])
    # the relay carried the loop and dropped some of it
    assert res['relay']['la->lb']['forwarded'] > 1000 and res['dropped'] > 0
    # the round trip crossed the relay twice: at least 2 × (5 − 2) ms of sim time
    assert res['rtt_sim_ms'] >= 2 * (5.0 - 2.0)
