"""The in-process "graph": the ground-side algorithms the ROS nodes run, fed from the simulator.

The same classes as the nodes — :class:`~aerial_manipulator.control.feedforward.TorqueFeedforward`,
:class:`~aerial_manipulator.estimation.angular_acceleration.AngularAccelerationFilter` and
:class:`~aerial_manipulator.control.l1.L1Augmentation` — wired as in docs/architecture.md:

* the angular-acceleration filter runs on every IMU sample (1 kHz); its model input is the
  firmware's commanded moment minus the feedforward it applied (``control/moment`` −
  ``control/feedforward``, what ``accel_estimator_node`` subscribes to). Subtracting the
  feedforward *as applied* matters: one sent 4 ms earlier differs enough to re-open the loop. The feedforward is subtracted because it only
  cancels the arm's reaction: the net torque on the airframe is the rest. Feeding the full
  moment closes an algebraic loop ff → θ̈̂ → ff whose gain is the arm's inertia about A over
  J_0 (≈ 1.7 here), which diverges;
* every ``rate_hz`` tick (500 Hz, the L1 adaptation period of 2 ms) the feedforward takes the
  arm command, the estimated pitch θ, the filtered rate and the estimated θ̈, and the L1 takes
  x = [angle, rate, x_I1, x_I2] per axis and the attitude reference; both results go back to
  the vehicle with :meth:`~aerial_manipulator.sim.simulator.Simulator.set_augmentation`.

Two taps: ``tap='vehicle'`` reads the IMU samples and the firmware state as they are produced
(the thesis' Simulink setting, everything co-located); ``tap='logs'`` uses only what the radio
delivers — the 100 Hz firmware logs, after the link latency — as the ROS graph does on the
real vehicle (then the filters step at the log rate).
"""
from __future__ import annotations

from aerial_manipulator.control.feedforward import TorqueFeedforward
from aerial_manipulator.control.l1 import L1Augmentation
from aerial_manipulator.estimation.angular_acceleration import AngularAccelerationFilter


class InProcessGraph:
    """Feedforward + angular acceleration + L1 on simulator data (see module doc).

    Parameters
    ----------
    vcfg : VehicleConfig
        The build the ground side believes in (its ``modelled_payload_kg`` is the feedforward's).
    feedforward : {'off', 'static', 'full'}, keyword-only
    l1 : bool, keyword-only
        Run the L1 augmentation (axes of ``l1.axes``).
    tap : {'vehicle', 'logs'}, keyword-only
    rate_hz : float, keyword-only
        Feedforward / L1 rate with ``tap='vehicle'``.
    inertial_gravity : bool, keyword-only
        True (the thesis): the feedforward gets the estimated pitch, so its gravity term uses
        inertial angles. False gives it θ = 0 (body-relative angles; rates and accelerations
        unchanged) — the quasi-static moment of a *free-flying* vehicle, whose thrust passes
        through the system's centre of mass; an experiment switch (see test_sim_targets).
    gravity_reference : {'world', 'specific_force'}, keyword-only
        The feedforward's gravity form (:mod:`aerial_manipulator.control.feedforward`);
        ``'specific_force'`` passes the accelerometer sample (``Telemetry.accel``, body
        frame, m/s²) of each tick, as ``feedforward_node`` passes imu.linear_acceleration.
    l1_inertia : {'vehicle', 'airframe'}, keyword-only
        J_0 of the L1 design (:meth:`~aerial_manipulator.control.l1.L1Augmentation.from_config`).
    """

    def __init__(self, vcfg, *, feedforward: str = 'off', l1: bool = False,
                 tap: str = 'vehicle', rate_hz: float = 500.0,
                 inertial_gravity: bool = True, gravity_reference: str = 'world',
                 l1_inertia: str = 'vehicle') -> None:
        self.ff = TorqueFeedforward(vcfg, mode=feedforward, gravity_reference=gravity_reference)
        self.accel = AngularAccelerationFilter.from_config(vcfg)
        self.l1 = L1Augmentation.from_config(vcfg, inertia=l1_inertia) if l1 else None
        self.use_ff = feedforward != 'off'
        self.inertial_gravity = inertial_gravity
        self.tap = tap
        self.period_s = 1.0 / rate_hz
        self.u_ff = 0.0
        self.u_l1 = (0.0, 0.0, 0.0)
        self._last_t = None

    def reset(self, arm_angles=(0.0, 0.0), gyro=(0.0, 0.0, 0.0)) -> None:
        """Restart all filters (servo estimate at ``arm_angles`` rad, body-relative)."""
        self.ff.reset(arm_angles)
        self.accel.reset(gyro)
        if self.l1 is not None:
            self.l1.reset()
        self.u_ff, self.u_l1, self._last_t = 0.0, (0.0, 0.0, 0.0), None
        self._imu_t = None

    def process(self, sim, out, arm_command) -> None:
        """Consume one :meth:`Simulator.step` output; push augmentation when a tick is due."""
        if self.tap == 'vehicle':
            fw = sim.firmware
            m, f = fw.moment, fw.feedforward
            net = (m[0] - f[0], m[1] - f[1], m[2] - f[2])
            for s in out.imu:
                self._accel_step(s.stamp, s.gyro, net)
            t = sim.time_s
            if self._last_t is None or t - self._last_t >= self.period_s - 1e-9:
                dt = self.period_s if self._last_t is None else t - self._last_t
                self._last_t = t
                tel = fw.telemetry(t)
                self._tick(sim, tel, arm_command, dt, t)
        else:
            for tel in out.logs:
                m, f = tel.moment, tel.feedforward
                self._accel_step(tel.stamp, tel.gyro, (m[0] - f[0], m[1] - f[1], m[2] - f[2]))
                dt = self.period_s if self._last_t is None else tel.stamp - self._last_t
                self._last_t = tel.stamp
                if dt > 0.0:
                    self._tick(sim, tel, arm_command, dt, tel.stamp)

    def _accel_step(self, stamp, gyro, moment) -> None:
        if self._imu_t is None:
            self.accel.reset(gyro)
        elif stamp > self._imu_t:
            self.accel.update(gyro, moment, stamp - self._imu_t)
        self._imu_t = stamp

    def _tick(self, sim, tel, arm_command, dt, stamp) -> None:
        pitch = tel.attitude[1] if self.inertial_gravity else 0.0
        rate = self.accel.rate_estimate
        acc = self.accel.estimate
        if self.use_ff:
            self.u_ff = self.ff.update(arm_command, pitch, float(rate[1]), float(acc[1]),
                                       dt, specific_force=tel.accel).torque_nm
            sim.set_augmentation((0.0, self.u_ff, 0.0), stamp, source='ff')
        if self.l1 is not None:
            states = [[tel.attitude[i], tel.gyro[i], tel.rate_integral[i],
                       tel.attitude_integral[i]] for i in range(3)]
            self.u_l1 = tuple(self.l1.update(states, tel.attitude_ref, dt).tolist())
            sim.set_augmentation(self.u_l1, stamp, source='l1')
