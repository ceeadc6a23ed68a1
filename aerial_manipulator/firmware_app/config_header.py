"""The firmware's numbers from ``config/vehicle.yaml``: the generated C header.

One source of truth: the vehicle app (``firmware/``) includes ``am_vehicle_config.h``, which
this module writes from :func:`~aerial_manipulator.vehicle_config.load_vehicle_config` — the
same derived values the Python firmware model uses (total mass, the airframe inertia with
its I_xz, the thesis mixer's matrices of :mod:`aerial_manipulator.model.mixing`, the thrust
limit 4 k_F ω_max²). The build runs it (``firmware/tools/gen_config.py``); ``make`` rebuilds
when the YAML changes. :func:`header_values` parses a header back to numbers so a test can
compare it with the YAML.

Every value is SI (see ``firmware/src/law/am_control.h``) and written with 9 significant
digits, enough to round-trip a float32.
"""
from __future__ import annotations

import math
import re

from aerial_manipulator.model.manipulator import GRAVITY_M_S2
from aerial_manipulator.control.position import PositionPI
from aerial_manipulator.model.mixing import Mixer

GUARD = 'AM_VEHICLE_CONFIG_H'


def config_values(cfg) -> dict[str, list[float]]:
    """Name → flat list of floats of every constant the C law takes from ``cfg``."""
    b, pp, g, q = cfg.baseline_pi, cfg.position_pi, cfg.geometric, cfg.quadrotor
    mixer = Mixer.from_config(cfg)
    pos = PositionPI.from_config(cfg)
    m = cfg.manipulator
    return {
        'DT_S': [1.0 / b.rate_hz],
        'POS_EVERY': [float(max(1, round(b.rate_hz / pp.rate_hz)))],
        'K_P1': list(b.k_p1), 'K_I1': list(b.k_i1), 'K_P2': list(b.k_p2),
        'K_I2': list(b.k_i2), 'K_D': list(b.k_d),
        'RATE_ILIMIT': list(b.rate_integral_limit), 'ATT_ILIMIT': list(b.attitude_integral_limit),
        'POS_KP': list(pp.k_p_1_s2), 'POS_KI': list(pp.k_i_1_s3), 'POS_KD': list(pp.k_d_1_s),
        'POS_ILIMIT': list(pp.integral_limit_m_s), 'POS_BAND_M': [pos.integration_band_m],
        'TAN_TILT': [math.tan(pos.tilt_limit_rad)],
        'MASS_KG': [cfg.total_mass_kg], 'GRAVITY': [GRAVITY_M_S2],
        'MAX_THRUST_N': [pos.max_thrust_n],
        'GEO_KX': list(g.k_x_n_per_m), 'GEO_KV': list(g.k_v_n_s_per_m),
        'GEO_KR': list(g.k_r_nm_per_rad), 'GEO_KW': list(g.k_omega_nm_s_per_rad),
        'INERTIA': q.inertia_kg_m2.matrix().ravel().tolist(),
        'MIX_INV': mixer.inverse_matrix.ravel().tolist(),
        'MIX_FWD': mixer.forward_matrix.ravel().tolist(),
        'U_MIN': [mixer.u_min], 'U_MAX': [mixer.u_max],
        'THRUST_MIN': [4.0 * mixer.params.thrust_coefficient * mixer.u_min],
        'THRUST_MAX': [4.0 * mixer.params.thrust_coefficient * mixer.u_max],
        'SERVO_CENTRE_US': list(cfg.servo_pwm.centre_us),
        'SERVO_GAIN_US_PER_RAD': list(cfg.servo_pwm.gain_us_per_rad),
        'SERVO_MIN_RAD': [m.joint1_limits_rad[0], m.joint2_limits_rad[0]],
        'SERVO_MAX_RAD': [m.joint1_limits_rad[1], m.joint2_limits_rad[1]],
        'SERVO_MIN_US': [cfg.servo_pwm.min_us], 'SERVO_MAX_US': [cfg.servo_pwm.max_us],
    }


def _literal(v: float) -> str:
    text = f'{v:.9g}'
    if not any(c in text for c in '.en'):
        text += '.0'
    return text + 'f'


def render_header(cfg) -> str:
    """The text of ``am_vehicle_config.h`` for ``cfg``: one ``#define AM_CFG_<NAME>`` each,
    a scalar or a brace initialiser."""
    lines = ['/* Generated from ' + (cfg.source or 'config/vehicle.yaml')
             + ' by aerial_manipulator.firmware_app.config_header: do not edit. */',
             f'#ifndef {GUARD}', f'#define {GUARD}', '']
    for name, values in config_values(cfg).items():
        if name == 'POS_EVERY':
            body = str(int(values[0])) + 'u'
        elif len(values) == 1:
            body = _literal(values[0])
        else:
            body = '{' + ', '.join(_literal(v) for v in values) + '}'
        lines.append(f'#define AM_CFG_{name} {body}')
    lines += ['', f'#endif /* {GUARD} */', '']
    return '\n'.join(lines)


_DEFINE = re.compile(r'^#define AM_CFG_(\w+) (.+)$', re.M)


def header_values(text: str) -> dict[str, list[float]]:
    """Parse a generated header back to name → list of floats (the inverse of
    :func:`render_header`, for the YAML ↔ header test)."""
    out = {}
    for name, body in _DEFINE.findall(text):
        nums = re.findall(r'[-+]?[0-9.]+(?:e[-+]?[0-9]+)?', body.replace('u', ''))
        out[name] = [float(n) for n in nums]
    return out
