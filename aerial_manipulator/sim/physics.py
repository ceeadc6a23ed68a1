"""The plant: MuJoCo multibody physics of airframe + arm + payload, rotors and servos.

Rotors
------
Each motor's speed ω_i (rad/s) follows its command with a first-order lag (exact
discretisation over the physics step), ``ω̇ = (ω_c − ω)/τ_m`` with τ_m =
``quadrotor.motor_time_constant_s``; the command is ``ω_c = √u_i`` clamped to
``[ω_min, ω_max]`` (``u_i`` the squared-speed command of the mixer, rad²/s²), or 0 with the
motors off. Thrust ``k_F ω²`` and drag torque ``k_Q ω²`` act at the four rotor sites
(:mod:`aerial_manipulator.sim.mjcf`).

Servos
------
Each servo's *internal* trajectory (angle, rate) integrates the servo law of thesis 2.2.1
(:func:`aerial_manipulator.model.servo.servo_acceleration`) from its body-relative command,
semi-implicit Euler at the physics step (rate first, then angle; at 1 kHz against the law's
omega_n = 20 rad/s the difference to the feedforward's RK4 estimate is ~1e-4 rad over a swing),
with the joint limits as the servo's stops (angle clamped, rate into the stop removed). The physical joint follows that trajectory through a stiff,
torque-limited PD (``servo.stiffness_nm_per_rad`` k_s, ``servo.damping_nm_s_per_rad`` d_s,
limit ``servo.torque_limit_nm``), realised as MuJoCo actuators, so the links' reaction on the
airframe comes out of the multibody physics, not out of the controllers' model. With
k_s = 2 N·m/rad the joints track the servo law within ~0.01 rad during a full 1 s swing
(``model_check`` reports the figure) — unless the torque limit binds, exactly like a real
servo that stalls. The physics is richer than the thesis' planar model on purpose:
translation coupling (the arm's reaction forces at A move the vehicle, and the vehicle's
acceleration loads the arm), centripetal and Coriolis terms, roll/yaw coupling through the
3-D inertias, the servo tracking error and the servos' torque limit.
"""
from __future__ import annotations

import math

import mujoco

from aerial_manipulator.checks import finite_array
from aerial_manipulator.model.servo import ServoParams, ServoState, servo_acceleration
from aerial_manipulator.sim.mjcf import build_model, set_payload_mass


class Plant:
    """Airframe, rotors, servos and payload integrated by MuJoCo at ``physics.timestep_s``.

    Parameters
    ----------
    vcfg : VehicleConfig
        The vehicle build.
    scfg : SimConfig
        The simulated world.
    payload_kg : float, keyword-only
        Tip payload at start, kg (the physical one; controllers may not know it).
    """

    def __init__(self, vcfg, scfg, *, payload_kg: float = 0.0) -> None:
        self.vcfg, self.scfg = vcfg, scfg
        self.model = build_model(vcfg, scfg, payload_kg=payload_kg)
        self.data = mujoco.MjData(self.model)
        # live views into ``data`` (stable for its lifetime): fetching them costs ~0.1 µs each
        self._ctrl = self.data.ctrl
        self.dt = self.model.opt.timestep
        q = vcfg.quadrotor
        self._k_f = q.thrust_coefficient_n_per_rad2_s2
        self._k_q = q.torque_coefficient_nm_per_rad2_s2
        self._w_min, self._w_max = q.rotor_speed_min_rad_s, q.rotor_speed_max_rad_s
        self._lag = 1.0 - math.exp(-self.dt / q.motor_time_constant_s)
        self._servo_params = ServoParams.from_config(vcfg.servo)
        m = vcfg.manipulator
        self._servo_limits = (m.joint1_limits_rad, m.joint2_limits_rad)
        self._servo_lead = scfg.servo.damping_nm_s_per_rad / scfg.servo.stiffness_nm_per_rad
        self.payload_kg = float(payload_kg)
        self._qacc_warning = self.data.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)]
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, *, position=(0.0, 0.0, None), yaw_rad: float = 0.0,
              arm_angles=(0.0, 0.0)) -> None:
        """Landed (or placed) at rest: airframe at ``position`` (m, world; z None = on the
        landing gear), heading ``yaw_rad``, servos and joints at body-relative ``arm_angles``."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        x, y, z = position
        d.qpos[0:3] = (x, y, self.scfg.physics.landing_gear_height_m if z is None else z)
        d.qpos[3:7] = (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))
        a, b = finite_array('arm_angles', arm_angles, (2,))
        d.qpos[7], d.qpos[8] = a, b - a
        self._servo_angle, self._servo_rate = [float(a), float(b)], [0.0, 0.0]
        self._servo_cmd = [float(a), float(b)]
        self.rotor_speed = [0.0, 0.0, 0.0, 0.0]
        self._rotor_cmd = [0.0, 0.0, 0.0, 0.0]
        self.motors_on = False
        self._diverged, self.diverged_at_s = False, None
        self._apply_servo_ctrl()
        mujoco.mj_forward(m, d)

    def set_payload(self, payload_kg: float) -> None:
        """Pick up / release: the tip point mass becomes ``payload_kg`` (see mjcf)."""
        set_payload_mass(self.model, self.data, payload_kg)
        self.payload_kg = float(payload_kg)

    # --------------------------------------------------------------- commands
    def set_rotor_commands(self, u_sq, *, motors_on: bool = True) -> None:
        """Squared rotor speed commands (4,), rad²/s², M1..M4; ``motors_on=False`` stops them."""
        lo, hi = self._w_min, self._w_max
        self.motors_on = bool(motors_on)
        cmd = self._rotor_cmd
        for i in range(4):
            w = math.sqrt(u_sq[i]) if u_sq[i] > 0.0 else 0.0
            cmd[i] = (lo if w < lo else (hi if w > hi else w)) if motors_on else 0.0

    def set_servo_commands(self, angles) -> None:
        """Body-relative servo angle commands (2,), rad (clamped by the servos' stops)."""
        self._servo_cmd = [float(angles[0]), float(angles[1])]

    # ------------------------------------------------------------------- step
    def step(self) -> None:
        """Advance one physics step: rotor lag, servo trajectories, MuJoCo step."""
        k, w, c, kf = self._lag, self.rotor_speed, self._rotor_cmd, self._k_f
        w0, w1, w2, w3 = w
        w0 += k * (c[0] - w0)
        w1 += k * (c[1] - w1)
        w2 += k * (c[2] - w2)
        w3 += k * (c[3] - w3)
        w[0], w[1], w[2], w[3] = w0, w1, w2, w3
        self._servo_step()
        ang, rate, lead = self._servo_angle, self._servo_rate, self._servo_lead
        self._ctrl[:] = (kf * w0 * w0, kf * w1 * w1, kf * w2 * w2, kf * w3 * w3,
                         ang[0] + lead * rate[0], ang[1] + lead * rate[1])
        mujoco.mj_step(self.model, self.data)
        if self._qacc_warning.number and not self._diverged:
            self.diverged, self.diverged_at_s = True, self.data.time

    @property
    def diverged(self) -> bool:
        """True once MuJoCo met a NaN/huge acceleration (it then resets the state itself:
        everything after ``diverged_at_s`` is not physics). Cleared by :meth:`reset`."""
        return self._diverged

    @diverged.setter
    def diverged(self, value: bool) -> None:
        self._diverged = bool(value)

    def _servo_step(self) -> None:
        # one semi-implicit Euler step of both servos' own trajectories, with their stops
        h, p, acc = self.dt, self._servo_params, servo_acceleration
        ang, rate, cmd = self._servo_angle, self._servo_rate, self._servo_cmd
        for i, (lo, hi) in enumerate(self._servo_limits):
            c = cmd[i]
            c = lo if c < lo else (hi if c > hi else c)
            v = rate[i] + h * acc(ang[i], rate[i], c, p)
            a = ang[i] + h * v
            if a < lo:
                a, v = lo, max(v, 0.0)
            elif a > hi:
                a, v = hi, min(v, 0.0)
            ang[i], rate[i] = a, v

    def _apply_servo_ctrl(self) -> None:
        ang, rate, lead = self._servo_angle, self._servo_rate, self._servo_lead
        ctrl = self._ctrl
        ctrl[4] = ang[0] + lead * rate[0]
        ctrl[5] = ang[1] + lead * rate[1]

    # --------------------------------------------------------------- readouts
    @property
    def time_s(self) -> float:
        """Simulation time, s."""
        return self.data.time

    @property
    def servo_state(self) -> ServoState:
        """The servos' internal trajectory, body-relative: rad, rad/s, rad/s^2."""
        p, lim = self._servo_params, self._servo_limits
        acc = tuple(servo_acceleration(self._servo_angle[i], self._servo_rate[i],
                                       min(max(self._servo_cmd[i], lim[i][0]), lim[i][1]), p)
                    for i in range(2))
        return ServoState(tuple(self._servo_angle), tuple(self._servo_rate), acc)

    def thrust_n(self) -> float:
        """Total rotor thrust, N (body +z)."""
        return sum(self.data.ctrl[0:4])

    def joint_angles(self) -> tuple[float, float]:
        """Physical body-relative link angles (α_B, β_B) = (q1, q1 + q2), rad."""
        q = self.data.qpos
        return q[7], q[7] + q[8]

    def joint_rates(self) -> tuple[float, float]:
        """Physical body-relative link rates, rad/s."""
        v = self.data.qvel
        return v[6], v[6] + v[7]

    def joint_torques(self) -> tuple[float, float]:
        """Torques the servos apply to their outputs (servo 1 on link 1, servo 2 via cable), N·m."""
        f = self.data.actuator_force
        return f[4], f[5]
