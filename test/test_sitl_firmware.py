"""The real Crazyflie firmware (SITL build) in the loop, seen through plain cflib.

Each test starts the cached SITL executable behind a :class:`SitlHub` on free ports (the
firmware takes its physics port on the command line; cflib's port is bound by the hub), so
nothing here uses 19850/19950. Marked slow: ~10–20 s each (start-up and calibration ~3 s).
Times of the firmware are its log timestamps (FreeRTOS ticks, ms); on a loaded host its tick
and the wall clock drift apart, and its timeouts count ticks.
"""
from __future__ import annotations

import threading
import time

import pytest

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from aerial_manipulator.crazyflie import sitl_protocol as sp
from aerial_manipulator.sim.config import load_sim_config
from sitl_support import ExtposeFeeder, needs_sitl, running_hub, stock_binary

pytestmark = [needs_sitl, pytest.mark.slow]
cflib.crtp.init_drivers()


def _connect(hub, tmp_path):
    return SyncCrazyflie(hub.uri, cf=Crazyflie(rw_cache=str(tmp_path / 'cache')))


def _wait(pred, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_cflib_gets_the_real_tocs_logs_at_100_hz_and_reads_back_a_param(tmp_path):
    with running_hub(tmp_path, motor_wait_s=0.05) as hub, _connect(hub, tmp_path) as scf:
        scf.wait_for_params()
        cf = scf.cf
        groups = set(cf.log.toc.toc)
        assert {'stabilizer', 'kalman', 'supervisor', 'motor', 'stateEstimate'} <= groups
        assert 'pm' not in groups                       # SITL: no battery
        n_log = sum(len(v) for v in cf.log.toc.toc.values())
        assert n_log > 300                              # 337 in this tree
        # the motor curve built in is this vehicle's (full duty = k_F ω_max² = 4.05 N)
        a = float(cf.param.get_value('quadSysId.pwmToThrustA'))
        assert a == pytest.approx(stock_binary()[1]['pwmToThrustA'], rel=1e-6)
        stamps = []
        lc = LogConfig('rate', period_in_ms=10)
        lc.add_variable('acc.z', 'float')
        lc.add_variable('gyro.x', 'float')
        steps = []                                  # the hub's clock when each sample came
        lc.data_received_cb.add_callback(lambda ts, data, _: (
            stamps.append((ts, data)), steps.append(hub.stats.steps)))
        cf.log.add_config(lc)
        answered = (hub.stats.steps, hub.stats.motor_packets)
        lc.start()
        assert _wait(lambda: len(stamps) >= 150, 10.0), f'{len(stamps)} samples'
        lc.stop()
        # with motor_wait_s the hub waits for the firmware's motor packet of every IMU
        # sample: one answer a step (free-running, a firmware the host scheduled late
        # answered 45-69 % of them);
        # 2 % slack for waits that ran out on a stalled host (HubStats.motor_timeouts)
        n_steps = hub.stats.steps - answered[0]
        n_motors = hub.stats.motor_packets - answered[1]
        assert n_motors >= 0.98 * n_steps, (n_steps, n_motors, hub.stats)
        ts = [s for s, _ in stamps]
        # the firmware's log timer: 10 ms a block, on average (a late log task stamps a
        # catch-up of several expirations with one tick: periods of 0 then, none lost)
        assert (ts[-1] - ts[0]) / (len(ts) - 1) == pytest.approx(10.0, abs=0.5)
        # firmware time is the hub's simulation time (1 tick = 1 physics step = 1 ms): the
        # least (receipt step − stamp), the link latency without its queueing, does not
        # drift over the 1.5 s. With the port's own wall-clock tick the firmware lost 10–30 %
        # of its ticks on a busy host, and the hub (which drops its own stalls) 6–17 % of
        # its steps: 100–400 ms over this window.
        lead = [k - t for k, t in zip(steps, ts)]
        drift = min(lead[-40:]) - min(lead[:40])
        assert abs(drift) <= 15, f'firmware clock drifted {drift} ms from the hub\'s'
        assert all(abs(d['acc.z'] - 1.0) < 0.05 for _, d in stamps)    # landed: +1 g
        fresh = threading.Event()
        cf.param.add_update_callback(group='posCtlPid', name='thrustBase',
                                     cb=lambda name, value: fresh.set())
        cf.param.set_value('posCtlPid.thrustBase', 26202)
        assert _wait(lambda: cf.param.get_value('posCtlPid.thrustBase') == '26202', 5.0)
        fresh.clear()
        cf.param.request_param_update('posCtlPid.thrustBase')      # read back from firmware
        assert fresh.wait(5.0)
        assert cf.param.get_value('posCtlPid.thrustBase') == '26202'
    assert hub.stats.refused == 0 and hub.stats.steps > 1000


def _supervisor_run(hub, cf, hover_count):
    """Arm, take off with the stock PID to 1 m on position setpoints (extpose from the
    room's Vicon), hover, then stop every setpoint as a dead bridge would; return the log
    rows and the firmware time (ms) of the last setpoint."""
    rows = []
    lc = LogConfig('sup', period_in_ms=10)
    for name in ('controller.roll', 'controller.pitch', 'motor.m1', 'motor.m2', 'motor.m3',
                 'motor.m4', 'stateEstimate.z'):
        lc.add_variable(name, 'float' if name.startswith(('controller', 'state')) else
                        'uint16_t')
    lc.data_received_cb.add_callback(lambda ts, data, _: rows.append((ts, data)))
    cf.log.add_config(lc)
    cf.param.set_value('posCtlPid.thrustBase', int(hover_count))
    lc.start()
    with ExtposeFeeder(hub, cf):
        time.sleep(1.0)
        cf.platform.send_arming_request(True)
        time.sleep(0.3)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 5.0:
            cf.commander.send_position_setpoint(0.0, 0.0, min(1.0, 0.2 + 0.5 *
                                                              (time.monotonic() - t0)), 0.0)
            time.sleep(0.02)
        # the last setpoint left now: its firmware time is the newest log stamp + up to a
        # log period (the sample in flight)
        t_last_ms = rows[-1][0] + 5
        _wait(lambda: rows[-1][0] > t_last_ms + 2300, 10.0)
    lc.stop()
    return rows, t_last_ms


@pytest.mark.filterwarnings('ignore::DeprecationWarning', 'ignore::UserWarning')
def test_supervisor_levels_at_half_a_second_and_stops_the_motors_at_two(tmp_path):
    vcfg, sysid, _ = stock_binary()
    hover = sp.motor_curve(sysid).count(vcfg.total_mass_kg * 9.80665 / 4.0)
    with running_hub(tmp_path) as hub, _connect(hub, tmp_path) as scf:
        rows, t_last = _supervisor_run(hub, scf.cf, hover)
    flying = [d for ts, d in rows if t_last - 500 < ts < t_last]
    assert flying and all(d['stateEstimate.z'] > 0.8 for d in flying), 'never hovered'
    assert all(d['motor.m1'] > 0 for d in flying)
    after = [(ts - t_last, d) for ts, d in rows if ts > t_last]
    level = next(t for t, d in after if d['controller.roll'] == 0.0
                 and d['controller.pitch'] == 0.0)
    off = next(t for t, d in after if all(d[f'motor.m{i}'] == 0 for i in range(1, 5)))
    fw = load_sim_config().firmware
    # the model's timeouts (config: 0.5 s, 2 s); bounds: one log period + one setpoint
    # period (10 + 20 ms) of not knowing the exact arrival, plus 30 ms of link and tick slip
    assert level / 1000.0 == pytest.approx(fw.setpoint_timeout_s, abs=0.06), after[:3]
    assert off / 1000.0 == pytest.approx(fw.motors_off_timeout_s, abs=0.06)
    # motors stayed on while levelling (the firmware holds altitude, it does not cut)
    assert all(d['motor.m1'] > 0 for t, d in after if t < off - 20)
    print(f'SITL supervisor: level after {level} ms, motors off after {off} ms '
          f'(firmware ticks after the last setpoint)')
