"""Plain cflib ↔ the virtual Crazyflie (simulator behind it) over UDP loopback.

The client side is cflib only; project code appears only to build the vehicle and to look at
the simulated state. Rates are measured on the vehicle's log timestamps, not the wall clock.
"""
from __future__ import annotations

import errno
import socket
import struct
import threading
import time

import numpy as np
import pytest

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from aerial_manipulator.crazyflie import protocol as p
from aerial_manipulator.crazyflie.sim_backend import SimBackend
from aerial_manipulator.crazyflie.virtual import VirtualCrazyflie
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.simulator import Simulator
from aerial_manipulator.vehicle_config import load_vehicle_config

cflib.crtp.init_drivers()


@pytest.fixture
def vehicle():
    sim = Simulator(load_vehicle_config(), load_sim_config(), seed=1)
    backend = SimBackend(sim)
    vcf = VirtualCrazyflie(backend, port=0).start()      # a free UDP port per test
    yield vcf, backend
    vcf.stop()


def _connect(vcf, tmp_path):
    return SyncCrazyflie(vcf.uri, cf=Crazyflie(rw_cache=str(tmp_path / 'cache')))


def _wait(pred, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_connect_downloads_both_tocs_and_a_param_write_reads_back(vehicle, tmp_path):
    vcf, backend = vehicle
    with _connect(vcf, tmp_path) as scf:
        scf.wait_for_params()
        cf = scf.cf
        log_names = {f'{g}.{n}' for g, names in cf.log.toc.toc.items() for n in names}
        assert {'gyro.x', 'acc.z', 'stateEstimate.qw', 'amctl.xI1Pitch', 'pm.vbat'} <= log_names
        assert len(log_names) == len(backend.log_variables)
        assert cf.param.toc.get_element_by_complete_name('stabilizer.controller').access == 1
        assert cf.param.get_value('amapp.timeoutMs') == '100'
        cf.param.set_value('amapp.timeoutMs', 40)
        fresh = threading.Event()
        cf.param.add_update_callback(group='amapp', name='timeoutMs',
                                     cb=lambda name, value: fresh.set())
        assert _wait(lambda: cf.param.get_value('amapp.timeoutMs') == '40')
        fresh.clear()
        cf.param.request_param_update('amapp.timeoutMs')        # read it back from the vehicle
        assert fresh.wait(5.0)
        assert cf.param.get_value('amapp.timeoutMs') == '40'
    assert backend.app.timeout_s == pytest.approx(0.040)
    # both TOCs are now cached by CRC: a second connection reads them from the cache
    assert len(list((tmp_path / 'cache').glob('*.json'))) == 2


def test_a_100_hz_log_block_delivers_gyro_data(vehicle, tmp_path):
    vcf, backend = vehicle
    samples = []
    with _connect(vcf, tmp_path) as scf:
        conf = LogConfig('gyro', 10)
        for axis in 'xyz':
            conf.add_variable(f'gyro.{axis}', 'float')
        conf.data_received_cb.add_callback(lambda ts, data, c: samples.append((ts, data)))
        scf.cf.log.add_config(conf)
        conf.start()
        assert _wait(lambda: len(samples) >= 120)
        conf.stop()                     # cflib sends the stop and returns; on a loaded host
        quiet = [len(samples), time.monotonic()]   # the vehicle took 140 ms to act on it

        def quiet_for(s: float) -> bool:
            if len(samples) != quiet[0]:
                quiet[:] = [len(samples), time.monotonic()]
            return time.monotonic() - quiet[1] >= s
        assert _wait(lambda: quiet_for(0.3), timeout_s=3.0), 'the block never stopped'
        n_stopped = len(samples)
        time.sleep(0.5)
        assert len(samples) == n_stopped                   # stopped: nothing for 0.5 s more
        # a block too long for one create packet (13 values as FP16: create + append),
        # then stop and delete: the vehicle's block table follows
        wide, got = LogConfig('wide', 50), []
        names = [f'{g}.{a}' for g in ('gyro', 'acc') for a in 'xyz'] + \
            [f'stateEstimate.q{a}' for a in 'xyzw'] + ['amctl.mx', 'amctl.my', 'amctl.mz']
        for name in names:
            wide.add_variable(name, 'FP16')
        wide.data_received_cb.add_callback(lambda ts, data, c: got.append(data))
        scf.cf.log.add_config(wide)
        wide.start()
        assert _wait(lambda: len(got) >= 3)
        assert set(got[-1]) == set(names) and got[-1]['stateEstimate.qw'] == pytest.approx(1.0)
        assert backend.sim.firmware.state == 'disarmed'
        assert len(vcf.services.log.block_ids) == 2
        wide.delete()
        conf.delete()
        assert _wait(lambda: not vcf.services.log.block_ids)
    stamps_ms = np.array([ts for ts, _ in samples])
    rate_hz = (len(stamps_ms) - 1) / ((stamps_ms[-1] - stamps_ms[0]) * 1e-3)
    assert rate_hz == pytest.approx(100.0, rel=0.02)
    assert np.median(np.diff(stamps_ms)) == 10
    # landed and still: the gyro reads its bias (sim.yaml imu.gyro_bias_rad_s), in deg/s
    gyro_deg_s = np.array([[d[f'gyro.{a}'] for a in 'xyz'] for _, d in samples])
    bias = np.degrees(backend.sim.scfg.imu.gyro_bias_rad_s)
    np.testing.assert_allclose(gyro_deg_s.mean(axis=0), bias, atol=0.05)


def test_extpose_and_setpoints_change_the_simulated_state(vehicle, tmp_path):
    vcf, backend = vehicle
    est = []
    with _connect(vcf, tmp_path) as scf:
        cf = scf.cf
        conf = LogConfig('pos', 20)
        for axis in 'xyz':
            conf.add_variable(f'stateEstimate.{axis}', 'float')
        conf.data_received_cb.add_callback(lambda ts, data, c: est.append(data))
        cf.log.add_config(conf)
        conf.start()
        # a pose 0.3 m off the truth in x: the onboard estimate follows the extpose
        for _ in range(40):
            cf.extpos.send_extpose(0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
            time.sleep(0.01)
        assert _wait(lambda: est and est[-1]['stateEstimate.x'] > 0.25, 3.0)
        assert abs(backend.sim.ground_truth().position[0]) < 1e-3
        cf.supervisor.send_arming_request(True)
        assert _wait(lambda: backend.sim.firmware.state == 'idle', 3.0)
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end and backend.sim.ground_truth().position[2] < 0.3:
            truth = backend.sim.ground_truth()
            cf.extpos.send_extpose(*truth.position, *truth.quaternion)
            cf.commander.send_position_setpoint(0.0, 0.0, 0.5, 0.0)
            time.sleep(0.01)
        assert backend.sim.firmware.state == 'flying'
        assert backend.sim.ground_truth().position[2] > 0.3      # it took off toward 0.5 m
        cf.supervisor.send_emergency_stop()
        assert _wait(lambda: backend.sim.firmware.state == 'stopped', 3.0)
    assert vcf.services.counts['extpose'] > 40


def _ask(sock, datagram: bytes, timeout_s: float = 1.0) -> bytes | None:
    sock.settimeout(timeout_s)
    sock.send(datagram)
    try:
        return sock.recv(64)
    except socket.timeout:
        return None


def test_malformed_and_unknown_packets_are_counted_and_ignored(vehicle):
    vcf, _ = vehicle
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(vcf.address)
    try:
        echo = p.packet(p.Port.LINK, p.LinkChannel.ECHO, b'ping')
        assert _ask(sock, echo) == echo
        malformed = [bytes(40),                                                # > 31 bytes
                     p.packet(p.Port.GENERIC_SETPOINT, 0, b'\x07\x00\x00'),     # short position
                     p.packet(p.Port.PARAM, p.ParamChannel.READ, b'\x01'),      # 1-byte id
                     p.packet(p.Port.LOCALIZATION, 1, b'\x08' + bytes(10))]     # short extpose
        unknown = [p.packet(0x1, 0, b'x'),                                     # no such port
                   p.packet(p.Port.LOG, p.LogChannel.TOC, b'\x01'),            # TOC v1
                   p.packet(p.Port.GENERIC_SETPOINT, 0, b'\x63' + bytes(16))]  # type 99
        for datagram in malformed + unknown:
            sock.send(datagram)
        assert _ask(sock, echo) == echo                  # still answering, in order
        assert vcf.stats.malformed == len(malformed)
        assert vcf.stats.unknown == len(unknown)
        # a well-formed request the vehicle refuses gets the firmware's errno answer
        bad_var = p.packet(p.Port.LOG, p.LogChannel.SETTINGS, bytes((6, 42, 0x77)) +
                           struct.pack('<H', 999))
        assert _ask(sock, bad_var) == p.packet(p.Port.LOG, p.LogChannel.SETTINGS,
                                               bytes((6, 42, errno.ENOENT)))
        info = _ask(sock, p.packet(p.Port.PARAM, 0, bytes((p.TocCommand.GET_INFO_V2,))))
        count, crc = struct.unpack_from('<HI', info, 2)
        assert count == 5 and crc == p.toc_crc(p.Port.PARAM, vcf.services.param_toc)  # amapp.version too
    finally:
        sock.close()


def test_pause_stops_answering_while_the_vehicle_runs_on(vehicle):
    vcf, backend = vehicle
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(vcf.address)
    try:
        echo = p.packet(p.Port.LINK, p.LinkChannel.ECHO, b'1')
        assert _wait(lambda: backend.time_s() > 0.0)        # its loop has stepped once
        t0 = backend.time_s()
        vcf.pause(0.5)
        assert _ask(sock, echo, timeout_s=0.2) is None
        assert vcf.stats.lost_while_paused == 1
        assert _wait(lambda: not vcf.paused, 2.0)
        assert _ask(sock, echo) == echo
        # the vehicle ran on through the pause (a frozen one stays at t0): at 1 × real time
        # it is 0.5 s on once its thread has had the CPU to get there
        assert _wait(lambda: backend.time_s() - t0 > 0.45, 5.0), backend.time_s() - t0
    finally:
        sock.close()
