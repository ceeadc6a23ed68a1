"""Shared set-up of the SITL tests: the cached firmware build and a hub around a simulator.

Every hub binds free ports (the firmware's physics link and cflib's ``udp://``), so tests can
run beside each other and beside other users of the default ports.
"""
from __future__ import annotations

import contextlib
import threading
import time

import pytest

from aerial_manipulator.crazyflie import sitl_build, sitl_protocol
from aerial_manipulator.crazyflie.sitl_hub import SitlHub
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.simulator import Simulator
from aerial_manipulator.vehicle_config import load_vehicle_config

REASON = sitl_build.unavailable_reason()
needs_sitl = pytest.mark.skipif(REASON is not None, reason=f'SITL firmware: {REASON}')


def stock_binary():
    """The stock SITL firmware with this vehicle's motor curve (built once, cached)."""
    vcfg = load_vehicle_config()
    sysid = sitl_protocol.vehicle_sysid(vcfg)
    return vcfg, sysid, sitl_build.sitl_binary(sysid=sysid)


@contextlib.contextmanager
def running_hub(tmp_path, *, binary=None, seed: int = 1, motor_wait_s: float = 0.0):
    """A started hub over a fresh landed simulator, ready (calibrated); ``hub.latest_pose``
    holds the newest Vicon pose; ``motor_wait_s`` as :class:`SitlHub`'s."""
    vcfg, sysid, stock = stock_binary()
    sim = Simulator(vcfg, load_sim_config(), seed=seed)
    holder = {}
    hub = SitlHub(sim, binary or stock, sysid, cflib_port=0, log_path=tmp_path / 'fw.log',
                  on_mocap=lambda pose: holder.__setitem__('pose', pose),
                  motor_wait_s=motor_wait_s)
    hub.latest = holder
    hub.start()
    try:
        assert hub.wait_ready(60.0), f'firmware never calibrated: {hub.stats}'
        yield hub
    finally:
        hub.stop()


class ExtposeFeeder:
    """Sends the newest Vicon pose of ``hub`` as extpose at ``rate_hz`` until stopped (the
    part of the bridge a plain-cflib test needs for the firmware's Kalman filter)."""

    def __init__(self, hub, cf, rate_hz: float = 100.0) -> None:
        self._hub, self._cf, self._period = hub, cf, 1.0 / rate_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> 'ExtposeFeeder':
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            pose = self._hub.latest.get('pose')
            if pose is not None:
                self._cf.extpos.send_extpose(*pose.position, *pose.quaternion)
            time.sleep(self._period)


def app_binary():
    """The SITL firmware with the vehicle app (``firmware/``), built once, cached."""
    from aerial_manipulator.firmware_app.native import FIRMWARE_DIR
    vcfg = load_vehicle_config()
    sysid = sitl_protocol.vehicle_sysid(vcfg)
    return sitl_build.sitl_binary(FIRMWARE_DIR, sysid=sysid, vcfg=vcfg)


class Hover:
    """Position setpoints (0, 0, ``z_m``, yaw 0) at 50 Hz from a thread until stopped: the
    commander input a bridge would give, for plain-cflib flights."""

    def __init__(self, cf, z_m: float) -> None:
        self._cf, self._z = cf, z_m
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.last_sent = None

    def __enter__(self) -> 'Hover':
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        t0 = time.monotonic()
        while not self._stop.is_set():
            z = min(self._z, 0.2 + 0.5 * (time.monotonic() - t0))     # a 0.5 m/s climb
            self._cf.commander.send_position_setpoint(0.0, 0.0, z, 0.0)
            self.last_sent = time.monotonic()
            time.sleep(0.02)
