"""The vehicle build: typed, validated parameters loaded from ``config/vehicle.yaml``.

One loader, shared by nodes, tools and the simulator. Every section is a frozen dataclass;
unknown keys, missing keys, wrong types, non-finite numbers and out-of-range values raise
:class:`~aerial_manipulator.errors.ConfigError` naming the dotted key (``quadrotor.mass_kg``).

Units are SI and in the key names. Angles are rad. The inertia convention is the aircraft one:

.. math::  \\mathcal I = \\begin{bmatrix} I_{xx} & 0 & -I_{xz} \\\\ 0 & I_{yy} & 0 \\\\
           -I_{xz} & 0 & I_{zz} \\end{bmatrix}, \\qquad I_{xz} = \\int x z \\, dm

which is the form under which the thesis' pitch equation (3.5.1) keeps its ``+I_xz (r^2 - p^2)``.

Over 400 lines: one dataclass per YAML section, all in one file, so the whole build's schema
is read in one place.
"""
from __future__ import annotations

import dataclasses
import math
import os
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from aerial_manipulator.errors import ConfigError

PACKAGE = 'aerial_manipulator'
SCHEMA_VERSION = 1


def _c(**constraints):
    """Field metadata: positive, nonneg, lo, hi, choices, length."""
    return field(metadata=constraints)


@dataclass(frozen=True)
class Inertia:
    """Airframe inertia about its centre of mass, body frame, kg·m² (aircraft sign of I_xz)."""

    xx: float = _c(positive=True)
    yy: float = _c(positive=True)
    zz: float = _c(positive=True)
    xz: float = _c()

    def matrix(self) -> np.ndarray:
        """The 3×3 inertia tensor, body frame, kg·m²."""
        return np.array([[self.xx, 0.0, -self.xz], [0.0, self.yy, 0.0], [-self.xz, 0.0, self.zz]])


@dataclass(frozen=True)
class Battery:
    capacity_mah: float = _c(positive=True)
    cells: int = _c(lo=1, hi=12)
    nominal_voltage_v: float = _c(positive=True)
    usable_fraction: float = _c(lo=0.05, hi=1.0)


@dataclass(frozen=True)
class Quadrotor:
    """Airframe and rotors (thesis 2.1). Motor command u_i is the squared rotor speed, rad²/s²."""

    mass_kg: float = _c(positive=True)
    inertia_kg_m2: Inertia = _c()
    arm_length_m: float = _c(positive=True)
    thrust_coefficient_n_per_rad2_s2: float = _c(positive=True)
    torque_coefficient_nm_per_rad2_s2: float = _c(positive=True)
    rotor_speed_min_rad_s: float = _c(nonneg=True)
    rotor_speed_max_rad_s: float = _c(positive=True)
    motor_time_constant_s: float = _c(positive=True)
    battery: Battery = _c()

    @property
    def max_rotor_thrust_n(self) -> float:
        """Thrust of one rotor at full speed, N."""
        return self.thrust_coefficient_n_per_rad2_s2 * self.rotor_speed_max_rad_s ** 2


@dataclass(frozen=True)
class Offset2D:
    x: float = _c()
    z: float = _c()


@dataclass(frozen=True)
class Link:
    """One arm link: length, centre-of-mass distance from its joint, mass, inertia about its CoM."""

    length_m: float = _c(positive=True)
    com_distance_m: float = _c(positive=True)
    mass_kg: float = _c(positive=True)
    inertia_com_kg_m2: float = _c(nonneg=True)


@dataclass(frozen=True)
class Manipulator:
    """The 2-link arm (thesis 2.2.2) with globally defined joint angles; limits body-relative."""

    servo_mass_kg: float = _c(nonneg=True)
    base_offset_m: Offset2D = _c()
    link1: Link = _c()
    link2: Link = _c()
    joint1_limits_rad: tuple[float, float] = _c(length=2, lo=-math.pi, hi=math.pi)
    joint2_limits_rad: tuple[float, float] = _c(length=2, lo=-math.pi, hi=math.pi)
    relative_limit_rad: float = _c(positive=True, hi=math.pi)
    modelled_payload_kg: float = _c(nonneg=True, hi=1.0)


@dataclass(frozen=True)
class Servo:
    """Servo law of thesis 2.2.1 (rates in rad/s², gains per s and per s²)."""

    k_vis_1_s: float = _c(positive=True)
    k_p_1_s2: float = _c(positive=True)
    control_saturation_rad_s2: float = _c(positive=True)
    torque_saturation_rad_s2: float = _c(positive=True)
    torque_limit_nm: float = _c(positive=True)


@dataclass(frozen=True)
class Estimator:
    """Complementary angular-acceleration filter gains: s² + K_P s + K_I (thesis 3.5.1)."""

    k_p_1_s: float = _c(positive=True)
    k_i_1_s2: float = _c(positive=True)


@dataclass(frozen=True)
class Feedforward:
    mode: str = _c(choices=('off', 'static', 'full'))


Triple = tuple[float, float, float]


@dataclass(frozen=True)
class BaselinePI:
    """Thesis eq. 3.1 per axis (roll, pitch, yaw)."""

    rate_hz: float = _c(lo=50.0, hi=5000.0)
    k_p1: Triple = _c(length=3, positive=True)
    k_i1: Triple = _c(length=3, nonneg=True)
    k_p2: Triple = _c(length=3, positive=True)
    k_i2: Triple = _c(length=3, nonneg=True)
    k_d: Triple = _c(length=3)
    rate_integral_limit: Triple = _c(length=3, positive=True)
    attitude_integral_limit: Triple = _c(length=3, positive=True)


@dataclass(frozen=True)
class PositionPI:
    rate_hz: float = _c(lo=10.0, hi=1000.0)
    k_p_1_s2: Triple = _c(length=3, positive=True)
    k_i_1_s3: Triple = _c(length=3, nonneg=True)
    k_d_1_s: Triple = _c(length=3, positive=True)
    tilt_limit_rad: float = _c(positive=True, hi=1.2)
    integral_limit_m_s: Triple = _c(length=3, positive=True)


@dataclass(frozen=True)
class Geometric:
    rate_hz: float = _c(lo=50.0, hi=5000.0)
    k_x_n_per_m: Triple = _c(length=3, positive=True)
    k_v_n_s_per_m: Triple = _c(length=3, positive=True)
    k_r_nm_per_rad: Triple = _c(length=3, positive=True)
    k_omega_nm_s_per_rad: Triple = _c(length=3, positive=True)


@dataclass(frozen=True)
class L1:
    axes: tuple[str, ...] = _c(choices=('roll', 'pitch', 'yaw'))
    adaptation_period_s: float = _c(positive=True, hi=0.1)
    filter_bandwidth_rad_s: float = _c(positive=True)
    filter_order: int = _c(lo=1, hi=6)
    sigma_limit_nm: float = _c(positive=True)


@dataclass(frozen=True)
class ServoPwm:
    """The servos' pulse (50 Hz frame, 1 µs steps) per joint: pulse = centre + gain · angle,
    the angle clamped to ``manipulator.jointN_limits_rad`` first, the pulse to
    [min_us, max_us] after (the servo's safe range). Angles body-relative, rad."""

    centre_us: tuple[float, float] = _c(length=2, lo=500.0, hi=2500.0)
    gain_us_per_rad: tuple[float, float] = _c(length=2, lo=-2000.0, hi=2000.0)
    min_us: float = _c(lo=500.0, hi=2500.0)
    max_us: float = _c(lo=500.0, hi=2500.0)


@dataclass(frozen=True)
class L1Geometric:
    """L1 augmentation of the geometric controller (control.l1_geometric)."""

    axes: tuple[str, ...] = _c(choices=('roll', 'pitch', 'yaw'))
    adaptation_period_s: float = _c(positive=True, hi=0.1)
    predictor_pole_1_s: float = _c(positive=True)
    filter_bandwidth_rad_s: float = _c(positive=True)
    sigma_limit_nm: float = _c(positive=True)


@dataclass(frozen=True)
class VehicleConfig:
    """The whole build. ``source`` is the file it came from (not a YAML key)."""

    schema_version: int = _c(lo=SCHEMA_VERSION, hi=SCHEMA_VERSION)
    quadrotor: Quadrotor = _c()
    manipulator: Manipulator = _c()
    servo: Servo = _c()
    estimator: Estimator = _c()
    feedforward: Feedforward = _c()
    baseline_pi: BaselinePI = _c()
    position_pi: PositionPI = _c()
    geometric: Geometric = _c()
    l1: L1 = _c()
    servo_pwm: ServoPwm = _c()
    l1_geometric: L1Geometric = _c()
    source: str = field(default='', compare=False, metadata={'internal': True})

    @property
    def total_mass_kg(self) -> float:
        """Airframe + servos + both links + the modelled payload, kg."""
        m = self.manipulator
        return (self.quadrotor.mass_kg + m.servo_mass_kg + m.link1.mass_kg + m.link2.mass_kg
                + m.modelled_payload_kg)


# --------------------------------------------------------------------------- building


def _fail(key: str, why: str) -> typing.NoReturn:
    raise ConfigError(f'{key}: {why}')


def _number(key: str, value, kind: type) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(key, f'expected a number, got {type(value).__name__} {value!r}')
    if kind is int:
        if isinstance(value, float) and not value.is_integer():
            _fail(key, f'expected a whole number, got {value!r}')
        return int(value)
    v = float(value)
    if not math.isfinite(v):
        _fail(key, f'must be finite, got {v!r}')
    return v


def _check_range(key: str, v, meta: dict) -> None:
    if isinstance(v, str):
        if 'choices' in meta and v not in meta['choices']:
            _fail(key, f'must be one of {list(meta["choices"])}, got {v!r}')
        return
    if meta.get('positive') and not v > 0:
        _fail(key, f'must be > 0, got {v!r}')
    if meta.get('nonneg') and not v >= 0:
        _fail(key, f'must be >= 0, got {v!r}')
    if 'lo' in meta and v < meta['lo']:
        _fail(key, f'must be >= {meta["lo"]}, got {v!r}')
    if 'hi' in meta and v > meta['hi']:
        _fail(key, f'must be <= {meta["hi"]}, got {v!r}')


def _convert(key: str, value, tp, meta: dict):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, key)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            _fail(key, f'expected a list, got {type(value).__name__} {value!r}')
        n = meta.get('length')
        if n is not None and len(value) != n:
            _fail(key, f'expected {n} values, got {len(value)}')
        item_tp = args[0]
        items = []
        for i, item in enumerate(value):
            ik = f'{key}[{i}]'
            conv = _number(ik, item, item_tp) if item_tp in (int, float) else item
            if item_tp is str and not isinstance(conv, str):
                _fail(ik, f'expected a string, got {item!r}')
            _check_range(ik, conv, meta)
            items.append(conv)
        return tuple(items)
    if tp is str:
        if not isinstance(value, str):
            _fail(key, f'expected a string, got {type(value).__name__} {value!r}')
        _check_range(key, value, meta)
        return value
    conv = _number(key, value, tp)
    _check_range(key, conv, meta)
    return conv


def _build(cls, mapping, prefix: str):
    if not isinstance(mapping, dict):
        _fail(prefix or '<root>', f'expected a mapping, got {type(mapping).__name__}')
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if not f.metadata.get('internal')]
    names = {f.name for f in fields}
    for k in mapping:
        if k not in names:
            _fail(f'{prefix}.{k}' if prefix else str(k), f'unknown key (known: {sorted(names)})')
    kwargs = {}
    for f in fields:
        key = f'{prefix}.{f.name}' if prefix else f.name
        if f.name not in mapping:
            _fail(key, 'missing')
        kwargs[f.name] = _convert(key, mapping[f.name], hints[f.name], dict(f.metadata))
    return cls(**kwargs)


def _cross_checks(cfg: VehicleConfig) -> None:
    m = cfg.manipulator
    for name in ('joint1_limits_rad', 'joint2_limits_rad'):
        lo, hi = getattr(m, name)
        if not lo < hi:
            _fail(f'manipulator.{name}', f'lower limit {lo} must be below upper limit {hi}')
    for link in ('link1', 'link2'):
        lk = getattr(m, link)
        if lk.com_distance_m > lk.length_m:
            _fail(f'manipulator.{link}.com_distance_m',
                  f'{lk.com_distance_m} exceeds the link length {lk.length_m}')
    q = cfg.quadrotor
    if q.rotor_speed_min_rad_s >= q.rotor_speed_max_rad_s:
        _fail('quadrotor.rotor_speed_min_rad_s', 'must be below rotor_speed_max_rad_s')
    hover_n = cfg.total_mass_kg * 9.80665
    if 4 * q.max_rotor_thrust_n <= hover_n:
        _fail('quadrotor.rotor_speed_max_rad_s',
              f'max thrust {4 * q.max_rotor_thrust_n:.3f} N cannot lift {hover_n:.3f} N')
    if not cfg.servo_pwm.min_us < cfg.servo_pwm.max_us:
        _fail('servo_pwm.min_us', f'{cfg.servo_pwm.min_us} must be below max_us '
              f'{cfg.servo_pwm.max_us}')
    if len(set(cfg.l1.axes)) != len(cfg.l1.axes):
        _fail('l1.axes', f'repeated axis in {list(cfg.l1.axes)}')


def config_from_mapping(data, *, source: str = '') -> VehicleConfig:
    """Build and validate a :class:`VehicleConfig` from an already-parsed YAML mapping."""
    cfg = _build(VehicleConfig, data, '')
    _cross_checks(cfg)
    return dataclasses.replace(cfg, source=source)


def default_config_path() -> Path:
    """``share/aerial_manipulator/config/vehicle.yaml`` when installed the ament way,
    else the ``config/`` directory of the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        p = Path(get_package_share_directory(PACKAGE)) / 'config' / 'vehicle.yaml'
        if p.is_file():
            return p
    except Exception:  # not installed the ament way: fall back to the source tree
        pass
    return Path(__file__).resolve().parent.parent / 'config' / 'vehicle.yaml'


def config_dir() -> Path:
    """Directory holding the package's YAML files (vehicle.yaml, sim.yaml, graph.yaml)."""
    return default_config_path().parent


def load_vehicle_config(path: str | os.PathLike | None = None, *,
                        overrides: dict | None = None) -> VehicleConfig:
    """Load and validate the vehicle build.

    Parameters
    ----------
    path : path-like, optional
        YAML file; default :func:`default_config_path`.
    overrides : dict, optional
        Nested mapping merged over the file's content before validation
        (e.g. ``{'manipulator': {'modelled_payload_kg': 0.025}}``).
    """
    p = Path(path) if path is not None else default_config_path()
    return load_yaml_config(p, config_from_mapping, what='vehicle config', overrides=overrides)


def load_yaml_config(path: Path, from_mapping, *, what: str, overrides: dict | None = None):
    """Read YAML at ``path``, merge ``overrides`` over it and build it with
    ``from_mapping(data, source=...)``; every failure is a ConfigError naming the file.

    Shared by this module and :mod:`aerial_manipulator.sim.config`.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f'cannot read {what} {p}: {exc.strerror}') from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f'{what} {p} is not valid YAML: {exc}') from exc
    if overrides:
        data = merge(data, overrides)
    try:
        return from_mapping(data, source=str(p))
    except ConfigError as exc:
        raise ConfigError(f'{p}: {exc}') from None


def merge(base, over):
    """``over`` merged into ``base`` (nested dicts merged key by key; anything else replaced)."""
    return _merge(base, over)


def _merge(base, over):
    if not isinstance(base, dict) or not isinstance(over, dict):
        return over
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(base.get(k), v) if isinstance(v, dict) else v
    return out
