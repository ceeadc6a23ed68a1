"""The firmware model with the vehicle app's compiled C law in the loop (``firmware_impl: c``).

:class:`CFirmware` is :class:`~aerial_manipulator.sim.firmware.Firmware` — same supervisor,
estimator (the firmware's own, modelled in Python) and timing — with the control law, the
augmentation hold and the mixer replaced by the C of ``firmware/src/law`` (built for the host,
:mod:`aerial_manipulator.firmware_app.claw`), float32 as on the vehicle:

* every 500 Hz tick ``am_control_cycle`` (PI cascade eq. 3.1 under the 100 Hz position loop,
  or geometric SE(3), or levelling; + augmentation; thesis mixer), cycle = ticks since start;
* each augmentation source ('ff', 'l1') is held by its own C receiver (``am_rx_hold_torque``,
  the app's rule 3) and dropped after ``firmware.augmentation_timeout_s`` by the C's rule 4
  (times rounded to whole µs, the vehicle clock's unit).

Differences from the Python law are float32 rounding (bounds in test/test_firmware_c.py).
"""
from __future__ import annotations

from aerial_manipulator.errors import ConfigError
from aerial_manipulator.firmware_app import claw
from aerial_manipulator.sim.firmware import Firmware

IMPLS = ('python', 'c')


class CFirmware(Firmware):
    """Firmware model flying the C law (see the module doc)."""

    def __init__(self, vcfg, scfg) -> None:
        self._lib = claw.load(vcfg)          # its numbers, overrides included
        self.claw = claw.CController(self._lib, scfg.firmware.controller,
                                     level_descent_m_s=scfg.firmware.level_descent_rate_m_s)
        timeout_ms = scfg.firmware.augmentation_timeout_s * 1000.0
        self._holds = {}
        for source in ('ff', 'l1'):
            self._holds[source] = claw.CReceiver(self._lib, 100)
            self._holds[source].rx.timeout_us = int(round(timeout_ms * 1000.0))
        super().__init__(vcfg, scfg)

    def reset(self, **kwargs) -> None:
        super().reset(**kwargs)
        for hold in self._holds.values():
            hold.rx.has_torque = 0

    def _reset_controllers(self) -> None:
        super()._reset_controllers()
        self.claw.reset()

    def receive_augmentation(self, time_s: float, torque_nm, source: str) -> None:
        super().receive_augmentation(time_s, torque_nm, source)
        self._holds[source].hold(torque_nm, _us(time_s))

    def _augmentation(self, time_s: float) -> tuple:
        t = _us(time_s)
        ff = self._holds['ff'].torque(t)
        l1 = self._holds['l1'].torque(t)
        self.feedforward = ff
        return ff[0] + l1[0], ff[1] + l1[1], ff[2] + l1[2]

    def _law(self, aug) -> None:
        out = law_cycle(self, self.claw, aug)
        self.attitude_ref = tuple(out.attitude_ref)
        self.moment = tuple(out.moment)
        self.thrust_n = out.achieved[0]
        self.u_sq = list(out.u_sq)

    def integrators(self) -> tuple[tuple, tuple]:
        return self.claw.rate_integral, self.claw.attitude_integral


def law_cycle(fw: Firmware, controller: claw.CController, aug):
    """One C control cycle on the state of the firmware model ``fw`` (its supervisor state,
    setpoint, onboard estimate, gyro and tick) with augmentation ``aug`` (3,) N·m."""
    if fw.state == 'levelling':
        kind, a, b = 'level', (0.0, 0.0, 0.0), 0.0
    else:
        kind, a, b = fw._setpoint
    return controller.cycle(kind, a, b, pos=fw.kalman.p, vel=fw.kalman.v,
                            quat=fw.mahony.quaternion, euler=fw.mahony.euler(), gyro=fw.gyro,
                            aug=aug, cycle=fw._tick - 1)


def _us(time_s: float) -> int:
    return int(round(time_s * 1e6))


def make_firmware(vcfg, scfg, impl: str = 'python') -> Firmware:
    """The firmware model of ``impl`` ('python' or 'c')."""
    if impl not in IMPLS:
        raise ConfigError(f"firmware_impl must be one of {list(IMPLS)}, got {impl!r}")
    return CFirmware(vcfg, scfg) if impl == 'c' else Firmware(vcfg, scfg)
