"""The flight test through the real firmware with its stock PID and with the app's PI cascade.

    python -m aerial_manipulator.tools.sitl_controllers [--controllers 1,5] [--seconds 6]

One SITL firmware (with the vehicle app) per controller index (``stabilizer.controller``:
1 = the firmware's own PID, 5 = the app's out-of-tree PI cascade in this fork), flown through
plain cflib by a driver in this process that does what the bridge's baseline does and no
more: extpose from the room's Vicon at 100 Hz, the hold point (0, 0, 1 m) as position
setpoints at 50 Hz, the flight test's arm profile as servo-only app packets at 50 Hz (no
torque: no feedforward, no L1). After take-off and 3 s of settling the 25 g payload goes on
(unknown to both controllers) and the mission window of ``--seconds`` starts. The stock PID
gets ``posCtlPid.thrustBase`` = this vehicle's hover duty (its default is a cf2's); every
other gain is the firmware's own.

Printed per controller, from the simulator's ground truth over the window: peak and RMS
|pitch| (deg; the hold needs none), peak and RMS position error (m), lost (|roll| or |pitch|
> 60° or below 0.2 m).
"""
from __future__ import annotations

import argparse
import math
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np


def _fly(controller: int, seconds: float, tmp: Path) -> dict:
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    from aerial_manipulator.crazyflie import sitl_build, sitl_protocol
    from aerial_manipulator.crazyflie.sitl_hub import SitlHub
    from aerial_manipulator.firmware_app.native import FIRMWARE_DIR
    from aerial_manipulator.model.rotation import quat_to_euler_zyx
    from aerial_manipulator.sim.mission import flight_test_scenario
    from aerial_manipulator.sim.config import load_sim_config
    from aerial_manipulator.sim.simulator import Simulator
    from aerial_manipulator.vehicle_config import load_vehicle_config
    cflib.crtp.init_drivers()
    vcfg = load_vehicle_config()
    sysid = sitl_protocol.vehicle_sysid(vcfg)
    binary = sitl_build.sitl_binary(FIRMWARE_DIR, sysid=sysid, vcfg=vcfg)
    scenario = flight_test_scenario(duration_s=seconds)
    hold = np.array(scenario.hold)
    latest, rows, clock = {}, [], {'t0': None}

    def on_truth(truth) -> None:
        if clock['t0'] is not None:
            rows.append((truth.stamp - clock['t0'], *truth.position,
                         *quat_to_euler_zyx(truth.quaternion)))
    sim = Simulator(vcfg, load_sim_config(), seed=0)
    hub = SitlHub(sim, binary, sysid, cflib_port=0, log_path=tmp / f'fw{controller}.log',
                  on_mocap=lambda pose: latest.__setitem__('pose', pose), on_truth=on_truth)
    with hub, SyncCrazyflie(_wait(hub), cf=Crazyflie(rw_cache=str(tmp / 'toc'))) as scf:
        cf = scf.cf
        cf.param.set_value('stabilizer.controller', controller)
        hover = sitl_protocol.motor_curve(sysid).count(vcfg.total_mass_kg * 9.80665 / 4)
        cf.param.set_value('posCtlPid.thrustBase', int(hover))
        t_of = lambda: 0.0 if clock['t0'] is None else sim.time_s - clock['t0']  # noqa: E731
        driver = GroundDriver(cf, lambda: latest.get('pose'), hold,
                              arm_of_t=lambda: tuple(scenario.arm(max(t_of(), 0.0)))).start()
        time.sleep(1.0)
        cf.platform.send_arming_request(True)
        time.sleep(6.0)                                 # take off (0.5 m/s) and settle
        hub.request_payload(scenario.payload_kg)
        clock['t0'] = sim.time_s
        time.sleep(seconds)
        driver.stop()
    a = np.array([r for r in rows if r[0] <= seconds])
    pitch = np.degrees(np.abs(a[:, 5]))
    e_p = np.linalg.norm(a[:, 1:4] - hold, axis=1)
    lost = bool(np.any(np.abs(a[:, 4:6]) > math.radians(60.0)) or np.any(a[:, 3] < 0.2))
    return {'peak_pitch_deg': float(pitch.max()), 'rms_pitch_deg': float(np.sqrt(np.mean(
        pitch ** 2))), 'peak_pos_m': float(e_p.max()), 'rms_pos_m': float(np.sqrt(np.mean(
            e_p ** 2))), 'lost': lost, 'resyncs': hub.stats.resyncs}


class GroundDriver:
    """What the bridge's baseline sends, from a thread: the newest Vicon pose
    (``latest_pose()``) as extpose at 100 Hz, ``hold`` (m, world, yaw 0) as position
    setpoints at 50 Hz and, with ``arm_of_t``, its servo angles as servo-only app packets at
    50 Hz (no torque)."""

    def __init__(self, cf, latest_pose, hold, *, arm_of_t=None) -> None:
        self._cf, self._pose, self._hold, self._arm = cf, latest_pose, tuple(hold), arm_of_t
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> 'GroundDriver':
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        from aerial_manipulator.crazyflie import appchannel_packet as ap
        n = 0
        while not self._stop.is_set():
            pose = self._pose()
            if pose is not None:
                self._cf.extpos.send_extpose(*pose.position, *pose.quaternion)
            if n % 2 == 0:
                self._cf.commander.send_position_setpoint(*self._hold, 0.0)
                if self._arm is not None:
                    self._cf.appchannel.send_packet(ap.encode_command(ap.AugmentationCommand(
                        seq=(n // 2) & 0xFFFF, torque_valid=False,
                        servo_rad=self._arm())))
            n += 1
            time.sleep(0.01)


def _wait(hub) -> str:
    if not hub.wait_ready(60.0):
        raise RuntimeError(f'the SITL firmware did not calibrate: {hub.stats}')
    return hub.uri


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--controllers', default='1,5')
    ap.add_argument('--seconds', type=float, default=6.0)
    args = ap.parse_args(argv)
    warnings.simplefilter('ignore')
    names = {1: 'stock PID', 5: 'app PI cascade'}
    print('| controller | peak pitch (deg) | RMS pitch (deg) | peak pos err (m) | '
          'RMS pos err (m) | lost | hub resyncs |')
    print('|---|---:|---:|---:|---:|---|---:|')
    with tempfile.TemporaryDirectory() as tmp:
        for c in (int(x) for x in args.controllers.split(',')):
            m = _fly(c, args.seconds, Path(tmp))
            print(f"| {names.get(c, c)} ({c}) | {m['peak_pitch_deg']:.2f} | "
                  f"{m['rms_pitch_deg']:.2f} | {m['peak_pos_m']:.3f} | {m['rms_pos_m']:.3f} | "
                  f"{m['lost']} | {m['resyncs']} |", flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
