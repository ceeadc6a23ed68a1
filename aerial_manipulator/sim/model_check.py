"""Cross-check of the MuJoCo plant against the thesis' arm model, and the coupling it ignores.

1. **Airframe fixed** (:func:`check_fixed_airframe`): for random states (airframe pitch θ,
   body-relative hinge angles q1, q2, their rates and accelerations, payload), MuJoCo's inverse
   dynamics (``mj_inverse``) for the two hinges must equal
   :meth:`~aerial_manipulator.model.manipulator.ArmModel.joint_torques` mapped to MuJoCo's
   coordinates. The globally defined angles are ``α = q1 + θ``, ``β = q1 + q2 + θ``, so with the
   airframe fixed ``(α̇, β̇) = J (q̇1, q̇2)`` with ``J = [[1, 0], [1, 1]]`` and, by virtual work,
   the generalized forces are ``Q = Jᵀ τ = (τ1 + τ2, τ2)``. Joint damping is removed for this
   check (``mj_inverse`` would otherwise subtract it as a passive force).
2. **Airframe free** (:func:`coupling_report`): during a flown manoeuvre, the wrench the arm
   really exerts on the airframe (``−cfrc_int`` of link 1's subtree, which includes the cable
   servo's reaction) against the thesis' planar ``τ_m = −(τ1 + τ2)`` evaluated on the links'
   actual inertial motion. The differences are the terms the thesis ignores (its future work):
   the reaction force at A (translation coupling), roll and yaw moments, and the pitch-moment
   error from the moving base.
"""
from __future__ import annotations

import math
import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np

from aerial_manipulator.model.manipulator import ArmModel, ArmParams
from aerial_manipulator.sim.mjcf import build_model, set_payload_mass


@dataclass(frozen=True)
class FixedCheck:
    """Worst relative error ‖Q_mj − Q_model‖ / ‖Q_model‖ over the samples, and their count."""

    max_relative_error: float
    samples: int


def _random_state(rng: np.random.Generator, vcfg):
    m = vcfg.manipulator
    a = rng.uniform(*m.joint1_limits_rad)
    lo2, hi2 = m.joint2_limits_rad
    rel = m.relative_limit_rad
    b = rng.uniform(max(lo2, a - rel), min(hi2, a + rel))
    theta = rng.uniform(-0.5, 0.5)
    rates = rng.uniform(-8.0, 8.0, 2)
    accels = rng.uniform(-200.0, 200.0, 2)
    return theta, a, b, rates, accels


def _inverse_arm(model, data, theta, a, b, rates, accels) -> tuple[float, float]:
    """MuJoCo's hinge generalized forces with the airframe held at pitch θ (no motion)."""
    data.qpos[:] = 0.0
    data.qpos[2] = 1.0
    data.qpos[3:7] = (math.cos(0.5 * theta), 0.0, math.sin(0.5 * theta), 0.0)
    data.qpos[7], data.qpos[8] = a, b - a
    data.qvel[:] = 0.0
    data.qvel[6], data.qvel[7] = rates[0], rates[1] - rates[0]
    data.qacc[:] = 0.0
    data.qacc[6], data.qacc[7] = accels[0], accels[1] - accels[0]
    mujoco.mj_inverse(model, data)
    return float(data.qfrc_inverse[6]), float(data.qfrc_inverse[7])


def check_fixed_airframe(vcfg, scfg, *, samples: int = 200, seed: int = 0) -> FixedCheck:
    """Compare ``mj_inverse`` with ArmModel eq. 2.1 on random states (see module doc).

    ``a, b`` are drawn as body-relative angles inside the joint and relative limits, rates in
    ±8 rad/s, accelerations in ±200 rad/s², pitch in ±0.5 rad, payload in [0, 50] g.
    """
    model = build_model(vcfg, scfg)
    model.dof_damping[:] = 0.0
    model.tendon_damping[:] = 0.0
    data = mujoco.MjData(model)
    arm = ArmModel(ArmParams.from_config(vcfg))
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(samples):
        payload = rng.uniform(0.0, 0.05)
        set_payload_mass(model, data, payload)
        arm.set_payload(payload)
        theta, a, b, rates, accels = _random_state(rng, vcfg)
        q1, q2 = _inverse_arm(model, data, theta, a, b, rates, accels)
        t1, t2 = arm.joint_torques(a + theta, b + theta, rates[0], rates[1],
                                   accels[0], accels[1])
        model_q = np.array([t1 + t2, t2])
        err = np.linalg.norm(np.array([q1, q2]) - model_q) / np.linalg.norm(model_q)
        worst = max(worst, float(err))
    return FixedCheck(worst, samples)


@dataclass(frozen=True)
class CouplingReport:
    """Peaks over a flown 1 s full swing (airframe free, PI baseline + full feedforward).

    All N·m or N, body frame, about/at the airframe's centre of mass:
    ``pitch_moment_peak`` — the arm's true pitch moment on the airframe;
    ``pitch_model_error_peak`` — true minus the thesis' τ_m on the links' actual motion;
    ``roll_moment_peak``, ``yaw_moment_peak`` — moments the planar model has none of;
    ``force_x_peak``, ``force_z_dynamic_peak`` — reaction force at A (the z part minus the
    arm's static weight): the translation coupling; ``servo_tracking_error_peak`` — rad,
    physical joint minus the servo law's trajectory.
    """

    pitch_moment_peak: float
    pitch_model_error_peak: float
    roll_moment_peak: float
    yaw_moment_peak: float
    force_x_peak: float
    force_z_dynamic_peak: float
    servo_tracking_error_peak: float


def _arm_wrench_on_airframe(model, data, link1: int, airframe: int):
    """(moment, force), body frame, that the arm (link 1's subtree) exerts on the airframe."""
    mujoco.mj_rnePostConstraint(model, data)
    f = data.cfrc_int[link1]
    r = data.xipos[airframe] - data.subtree_com[model.body_rootid[link1]]
    moment = f[:3] - np.cross(r, f[3:])
    R = data.xmat[airframe].reshape(3, 3)
    return R.T @ (-moment), R.T @ (-f[3:])


def coupling_report(vcfg, scfg, *, seed: int = 0) -> CouplingReport:
    """Fly the 1 s swing of fig. 5.2 and measure what the planar model leaves out."""
    from aerial_manipulator.sim.graph import InProcessGraph
    from aerial_manipulator.sim.scenarios import swing_profile
    from aerial_manipulator.sim.simulator import Simulator
    sim = Simulator(vcfg, scfg, seed=seed)
    profile = swing_profile(3.0, settle_s=1.0)
    sim.reset(airborne=True, arm_angles=profile(0.0))
    graph = InProcessGraph(vcfg, feedforward='full')
    graph.reset(profile(0.0))
    m, d = sim.plant.model, sim.plant.data
    link1 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, 'link1')
    frame = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, 'airframe')
    arm = ArmModel(ArmParams.from_config(vcfg), sim.plant.payload_kg)
    weight = (vcfg.manipulator.link1.mass_kg + vcfg.manipulator.link2.mass_kg) * \
        scfg.physics.gravity_m_s2
    peaks = np.zeros(7)
    while sim.time_s < 4.5:
        t = sim.time_s
        sim.set_arm_command(profile(t), t)
        sim.set_attitude_setpoint((0.0, 0.0, 0.0), 1.0, t)
        out = sim.step(2)
        graph.process(sim, out, profile(t))
        if sim.time_s < 2.9:
            continue
        moment, force = _arm_wrench_on_airframe(m, d, link1, frame)
        g = sim.ground_truth()
        acc = d.qacc
        th_dd = acc[4]
        model_tau = arm.reaction_torque(*g.arm_angles_inertial, *g.arm_rates_inertial,
                                        acc[6] + th_dd, acc[6] + acc[7] + th_dd)
        servo = sim.plant.servo_state.angle
        track = max(abs(servo[0] - g.arm_angles[0]), abs(servo[1] - g.arm_angles[1]))
        row = (moment[1], moment[1] - model_tau, moment[0], moment[2], force[0],
               force[2] + weight, track)
        peaks = np.maximum(peaks, np.abs(row))
    return CouplingReport(*(float(x) for x in peaks))


def main() -> int:
    """``python -m aerial_manipulator.sim.model_check``: print both checks."""
    from aerial_manipulator.sim.config import load_sim_config
    from aerial_manipulator.vehicle_config import load_vehicle_config
    vcfg, scfg = load_vehicle_config(), load_sim_config()
    fixed = check_fixed_airframe(vcfg, scfg)
    print(f'airframe fixed: max relative error mj_inverse vs ArmModel = '
          f'{fixed.max_relative_error:.2e} over {fixed.samples} random states')
    rep = coupling_report(vcfg, scfg)
    print('airframe free, flown 1 s swing (peaks):')
    for name, value in dataclasses.asdict(rep).items():
        print(f'  {name:28s} {value:.3e}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
