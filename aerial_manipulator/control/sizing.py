"""Design basis of the committed tune, computed from the config (run it: ``python -m
aerial_manipulator.control.sizing``): the inertia the loops are designed on, their
crossover and margins, and the anti-windup clamps sized from the worst static moment.

Design inertia
--------------
The servos hold the arm rigid, so the attitude loops move the whole vehicle
(:func:`~aerial_manipulator.model.vehicle_inertia.vehicle_inertia`). Roll and pitch are
designed on the hanging arm with the modelled payload (5.94e-4 kg·m² on this build, 2.2× the
airframe's I_yy): pitch inertia does not change as a straight arm swings; roll drops to the
airframe's 2.7e-4 with the arm reaching (the loop is then 2.2× faster, margins below).
An unmodelled 25 g payload raises pitch to 1.6e-3 (2.7×): the L1 augmentation's case.

Loop margins
------------
Broken at the plant input, the PI cascade of eq. 3.1 (k_D = 0) on J s² with the motor lag
1/(τ s + 1) and a pure delay d (sampling + computation) is

.. math:: L(s) = (k_{P1} + k_{I1}/s)\\,(1 + (k_{P2} + k_{I2}/s)/s)\\,
          \\frac{e^{-s d}}{J s^2 (τ s + 1)}

:func:`loop_margins` returns its crossover (|L| = 1, the highest), phase margin and delay
margin (PM / ω_c), by a dense frequency sweep.

The geometric controller's attitude loop, linearised (e_R ≈ the angle error), is
L(s) = (K_R + K_Ω s) e^{−s d} / (J s² (τ s + 1)); :func:`geometric_margins` gives the same
three numbers for it.

Height loop
-----------
z is not behind the attitude loop: :class:`~aerial_manipulator.control.position.PositionPI`
commands a_d,z and the thrust m a_d,z / (cos φ cos θ) delivers it through the motor lag
alone. Broken at the plant input (acceleration), with the velocity fed back directly,

.. math:: L(s) = \\frac{k_D s^2 + k_P s + k_I}{s^3}\\,\\frac{e^{-s d}}{τ s + 1}

(:func:`height_margins`; d = :data:`HEIGHT_DELAY_S`), closed loop s³ + k_D s² + k_P s + k_I
without lag and delay. An unmodelled payload Δm adds weight the controller's mass m does not
know: before the integrator acts, m (g + k_P e) = (m + Δm) g, so the vehicle sags by
e = Δm g / (m k_P) (:func:`height_sag_m`). The integrand is clipped to ±0.1 m, so a sag
beyond that is removed only at 0.1 k_I m/s³: k_P, not k_I, is what bounds a pick-up.

Anti-windup clamps
------------------
The steady moment the clamped integrators can hold is k_I1 L_1 + k_P1 k_I2 L_2
(:mod:`.pi_baseline`). The worst static moment is the arm plus the design payload reaching
horizontally (|sin| = 1, inside the ±100° servo travel): g (m_1 l_1 + m_2c l_a + m_2c l_2c).
:func:`rate_integral_limit` gives the L_1 that holds ``margin`` times that with L_2 kept.
"""
from __future__ import annotations

import math

import numpy as np

from aerial_manipulator.model.vehicle_inertia import static_arm_moment_nm, vehicle_inertia

#: [thesis] the 25 g payload of chapter 5, the design case of the clamps.
DESIGN_PAYLOAD_KG = 0.025
#: Margin of the integrator authority over the worst static moment.
CLAMP_MARGIN = 1.5
#: Rate-loop crossover target of the design, rad/s (k_P1 = J · this): below 1/τ_motor = 40.
RATE_CROSSOVER_RAD_S = 20.0
#: Delay in the onboard loop: one 500 Hz sample of ZOH (half a period) plus computation.
ONBOARD_DELAY_S = 0.002
#: Delay in the height loop: the Vicon's 8 ms (config/sim.yaml), half a period of the
#: 100 Hz position loop, and the onboard loop's 2 ms.
HEIGHT_DELAY_S = 0.015


def design_inertia(cfg) -> np.ndarray:
    """(I_xx, I_yy, I_zz), kg·m², of the whole vehicle, arm hanging, modelled payload."""
    return np.diag(vehicle_inertia(cfg, (0.0, 0.0))).copy()


def modelled_payload_scale(cfg) -> tuple[float, np.ndarray]:
    """How the geometric gains follow a modelled payload: (m / m_0, J / J_0 per axis).

    ``vehicle.yaml``'s geometric gains are designed on the build without a payload (total
    mass m_0, design inertia J_0 of :func:`design_inertia`). A payload the controllers know
    (``manipulator.modelled_payload_kg``) is part of the plant they are designed on:

    * K_x, K_v scale with m, so the position loop's ω and ζ stay as designed;
    * K_R scales with J, so the attitude stiffness K_R/J — the attitude error per N·m of
      arm moment, relative to the inertia — stays as designed. Unscaled, the arm + 25 g
      reaching horizontally (0.079 N·m) needs sin e_R = 0.61 of the no-payload
      K_R = 0.13 N·m/rad; e_R's moment is at most K_R, and the vehicle is lost;
    * K_Ω is kept: with full feedforward the arm's inertia is cancelled (eq. 3.3 on inertial
      angles) and the loop's high-frequency gain K_Ω/J meets the airframe's inertia alone;
      scaled by 2.7 with K_R it is unstable there. With 25 g: pitch crossover 18.6 rad/s,
      PM 28°, delay margin 26 ms (the no-payload design: 35 rad/s, 37°, 19 ms).

    The caller applies the ratios (:meth:`~aerial_manipulator.control.geometric.
    GeometricController.from_config`); with no modelled payload both are 1.
    """
    import dataclasses
    bare = dataclasses.replace(cfg, manipulator=dataclasses.replace(
        cfg.manipulator, modelled_payload_kg=0.0))
    m_ratio = cfg.total_mass_kg / bare.total_mass_kg
    return m_ratio, design_inertia(cfg) / design_inertia(bare)


def worst_static_moment_nm(cfg, payload_kg: float = DESIGN_PAYLOAD_KG) -> float:
    """Arm + tip payload reaching horizontally, vehicle level: the largest |τ_m|, N·m."""
    return static_arm_moment_nm(cfg, (math.pi / 2, math.pi / 2), payload_kg)


def loop_transfer(w, j, k_p1, k_i1, k_p2, k_i2, *, tau_s, delay_s):
    """L(jω) of the cascade broken at the plant input (module doc), complex array."""
    s = 1j * np.asarray(w, dtype=float)
    c1 = k_p1 + k_i1 / s
    c2 = k_p2 + k_i2 / s
    return c1 * (1.0 + c2 / s) * np.exp(-s * delay_s) / (j * s * (tau_s * s + 1.0))


def loop_margins(j, k_p1, k_i1, k_p2, k_i2, *, tau_s, delay_s=ONBOARD_DELAY_S) -> dict:
    """Crossover ω_c (rad/s), phase margin (deg) and delay margin (s) of :func:`loop_transfer`."""
    w = np.logspace(-1, 3, 40000)
    l = loop_transfer(w, j, k_p1, k_i1, k_p2, k_i2, tau_s=tau_s, delay_s=delay_s)
    above = np.nonzero(np.abs(l) >= 1.0)[0]
    wc = float(w[above[-1]])
    pm = 180.0 + math.degrees(float(np.angle(l[above[-1]])))
    pm = (pm + 180.0) % 360.0 - 180.0
    return {'crossover_rad_s': wc, 'phase_margin_deg': pm,
            'delay_margin_s': math.radians(pm) / wc}


def geometric_margins(j, k_r, k_omega, *, tau_s, delay_s=ONBOARD_DELAY_S) -> dict:
    """Crossover (rad/s), phase margin (deg), delay margin (s) of the geometric attitude loop."""
    w = np.logspace(-1, 3, 40000)
    s = 1j * w
    l = (k_r + k_omega * s) * np.exp(-s * delay_s) / (j * s * s * (tau_s * s + 1.0))
    i = np.nonzero(np.abs(l) >= 1.0)[0][-1]
    pm = 180.0 + math.degrees(float(np.angle(l[i])))
    return {'crossover_rad_s': float(w[i]), 'phase_margin_deg': pm,
            'delay_margin_s': math.radians(pm) / float(w[i])}


def rate_integral_limit(cfg, axis: int = 1, *, payload_kg: float = DESIGN_PAYLOAD_KG,
                        margin: float = CLAMP_MARGIN) -> float:
    """L_1 (rad) so that k_I1 L_1 + k_P1 k_I2 L_2 = margin × the worst static moment."""
    b = cfg.baseline_pi
    held_by_attitude = b.k_p1[axis] * b.k_i2[axis] * b.attitude_integral_limit[axis]
    return (margin * worst_static_moment_nm(cfg, payload_kg) - held_by_attitude) / b.k_i1[axis]


def height_margins(k_p, k_i, k_d, *, tau_s, delay_s=HEIGHT_DELAY_S) -> dict:
    """Crossover (rad/s), phase margin (deg), delay margin (s) of the height loop (module doc)."""
    w = np.logspace(-2, 3, 50000)
    s = 1j * w
    l = (k_d * s * s + k_p * s + k_i) * np.exp(-s * delay_s) / (s ** 3 * (tau_s * s + 1.0))
    i = np.nonzero(np.abs(l) >= 1.0)[0][-1]
    pm = 180.0 + math.degrees(float(np.angle(l[i])))
    pm = (pm + 180.0) % 360.0 - 180.0
    return {'crossover_rad_s': float(w[i]), 'phase_margin_deg': pm,
            'delay_margin_s': math.radians(pm) / float(w[i])}


def height_sag_m(cfg, payload_kg: float = DESIGN_PAYLOAD_KG) -> float:
    """Δm g / (m k_P,z): how far an unmodelled payload pulls the vehicle down before the
    position integrator acts, m (module doc)."""
    return payload_kg * 9.80665 / (cfg.total_mass_kg * cfg.position_pi.k_p_1_s2[2])


def position_integral_authority_n(cfg) -> float:
    """The z force the position loop's clamped integral can hold, N: m k_I,z L_z."""
    p = cfg.position_pi
    return cfg.total_mass_kg * p.k_i_1_s3[2] * p.integral_limit_m_s[2]


def integrator_authority_nm(cfg, axis: int = 1) -> float:
    """k_I1 L_1 + k_P1 k_I2 L_2 of the configured clamps, N·m."""
    b = cfg.baseline_pi
    return (b.k_i1[axis] * b.rate_integral_limit[axis]
            + b.k_p1[axis] * b.k_i2[axis] * b.attitude_integral_limit[axis])


def report(cfg) -> str:
    """The design numbers above as text."""
    j = design_inertia(cfg)
    b, tau = cfg.baseline_pi, cfg.quadrotor.motor_time_constant_s
    lines = [f'design inertia (arm hanging) {np.array2string(j, precision=4)} kg m^2; '
             f'with {DESIGN_PAYLOAD_KG * 1e3:.0f} g: '
             f'{vehicle_inertia(cfg, payload_kg=DESIGN_PAYLOAD_KG)[1, 1]:.3e} (pitch)']
    reach = vehicle_inertia(cfg, (-math.pi / 2, -math.pi / 2))[0, 0]
    cases = (('roll', 0, j[0]), ('roll, arm reaching', 0, reach), ('pitch', 1, j[1]),
             ('pitch + 25 g', 1, vehicle_inertia(cfg, payload_kg=DESIGN_PAYLOAD_KG)[1, 1]),
             ('yaw', 2, j[2]))
    for name, i, ji in cases:
        m = loop_margins(ji, b.k_p1[i], b.k_i1[i], b.k_p2[i], b.k_i2[i], tau_s=tau)
        lines.append(f'{name:20s} J {ji:.3e}: crossover {m["crossover_rad_s"]:.1f} rad/s, '
                     f'PM {m["phase_margin_deg"]:.1f} deg, delay margin '
                     f'{m["delay_margin_s"] * 1e3:.1f} ms')
    geo = cfg.geometric
    for name, i, ji in cases:
        m = geometric_margins(ji, geo.k_r_nm_per_rad[i], geo.k_omega_nm_s_per_rad[i], tau_s=tau)
        lines.append(f'geometric {name:20s}: crossover {m["crossover_rad_s"]:.1f} rad/s, '
                     f'PM {m["phase_margin_deg"]:.1f} deg, delay margin '
                     f'{m["delay_margin_s"] * 1e3:.1f} ms')
    import dataclasses
    pay = dataclasses.replace(cfg, manipulator=dataclasses.replace(
        cfg.manipulator, modelled_payload_kg=DESIGN_PAYLOAD_KG))
    _, ratio = modelled_payload_scale(pay)
    m = geometric_margins(design_inertia(pay)[1], geo.k_r_nm_per_rad[1] * ratio[1],
                          geo.k_omega_nm_s_per_rad[1], tau_s=tau)
    lines.append(f'geometric pitch, {DESIGN_PAYLOAD_KG * 1e3:.0f} g modelled (K_R x '
                 f'{ratio[1]:.2f}): crossover {m["crossover_rad_s"]:.1f} rad/s, PM '
                 f'{m["phase_margin_deg"]:.1f} deg, delay margin {m["delay_margin_s"] * 1e3:.1f} ms')
    lines.append(f'worst static moment {worst_static_moment_nm(cfg):.4f} N m; x {CLAMP_MARGIN}'
                 f' needs L1 = {rate_integral_limit(cfg):.3f} rad (configured '
                 f'{b.rate_integral_limit[1]}), authority {integrator_authority_nm(cfg):.4f} N m')
    p = cfg.position_pi
    h = height_margins(p.k_p_1_s2[2], p.k_i_1_s3[2], p.k_d_1_s[2], tau_s=tau)
    lines.append(f'height loop: crossover {h["crossover_rad_s"]:.1f} rad/s, PM '
                 f'{h["phase_margin_deg"]:.1f} deg, delay margin {h["delay_margin_s"] * 1e3:.0f}'
                 f' ms; an unmodelled {DESIGN_PAYLOAD_KG * 1e3:.0f} g sags it '
                 f'{height_sag_m(cfg) * 100:.1f} cm before the integrator acts')
    w = DESIGN_PAYLOAD_KG * 9.80665
    lines.append(f'position z integral authority {position_integral_authority_n(cfg):.3f} N '
                 f'= {position_integral_authority_n(cfg) / w:.2f}x the design payload weight')
    return '\n'.join(lines)


if __name__ == '__main__':
    from aerial_manipulator.vehicle_config import load_vehicle_config
    print(report(load_vehicle_config()))
