"""The simulation's own parameters: typed, validated, loaded from ``config/sim.yaml``.

Same rules and error style as :mod:`aerial_manipulator.vehicle_config` (it reuses that
module's builder): unknown, missing, mistyped, non-finite or out-of-range keys raise
:class:`~aerial_manipulator.errors.ConfigError` naming the dotted key (``imu.rate_hz``).
SI units, in the key names.
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

# The vehicle loader's field-metadata helper, builder and merge are the package's one
# implementation of "typed YAML with named errors"; sharing them keeps both files identical.
from aerial_manipulator.vehicle_config import (Offset2D, _build, _c, _fail, config_dir, merge,
                                               load_yaml_config)

SIM_SCHEMA_VERSION = 1
#: MuJoCo's integrators, by their MJCF names.
INTEGRATORS = ('Euler', 'implicitfast', 'implicit', 'RK4')
Triple = tuple[float, float, float]


@dataclass(frozen=True)
class Physics:
    """MuJoCo world: time step s, integrator (MuJoCo's name, chosen by
    :mod:`aerial_manipulator.sim.accuracy`), gravity m/s², ground plane, arm-base shift m,
    gear height m."""

    timestep_s: float = _c(lo=1e-4, hi=0.005)
    integrator: str = _c(choices=INTEGRATORS)
    gravity_m_s2: float = _c(nonneg=True, hi=20.0)
    ground_plane: bool = _c()
    extra_base_offset_m: Offset2D = _c()
    landing_gear_height_m: float = _c(positive=True, hi=0.5)


@dataclass(frozen=True)
class ServoRealisation:
    """PD (N·m/rad, N·m·s/rad) by which each joint follows its servo model trajectory."""

    stiffness_nm_per_rad: float = _c(positive=True)
    damping_nm_s_per_rad: float = _c(nonneg=True)
    joint_damping_nm_s_per_rad: float = _c(nonneg=True)


@dataclass(frozen=True)
class Firmware:
    """Onboard controller choice, supervisor timeouts (s) and state-estimator gains."""

    controller: str = _c(choices=('pi', 'geometric'))
    setpoint_timeout_s: float = _c(positive=True)
    motors_off_timeout_s: float = _c(positive=True)
    augmentation_timeout_s: float = _c(positive=True)
    arm_command_timeout_s: float = _c(positive=True)
    level_descent_rate_m_s: float = _c(nonneg=True, hi=2.0)
    mahony_kp_1_s: float = _c(nonneg=True)
    mahony_ki_1_s2: float = _c(nonneg=True)
    mocap_attitude_gain_1_s: float = _c(nonneg=True, hi=240.0)
    kalman_accel_noise_m_s2: float = _c(positive=True)
    kalman_position_noise_m: float = _c(positive=True)


@dataclass(frozen=True)
class Imu:
    """Gyro (rad/s) and accelerometer (m/s²) white noise density and constant bias, body frame."""

    rate_hz: float = _c(lo=1.0, hi=1000.0)
    gyro_noise_density_rad_s_sqrt_hz: float = _c(nonneg=True)
    gyro_bias_rad_s: Triple = _c(length=3)
    accel_noise_density_m_s2_sqrt_hz: float = _c(nonneg=True)
    accel_bias_m_s2: Triple = _c(length=3)


@dataclass(frozen=True)
class Mocap:
    """Vicon: rate Hz, white noise (m, rad), latency s, dropout windows (start s, duration s)."""

    rate_hz: float = _c(lo=1.0, hi=1000.0)
    position_noise_m: float = _c(nonneg=True)
    attitude_noise_rad: float = _c(nonneg=True)
    latency_s: float = _c(nonneg=True, hi=1.0)
    dropout_starts_s: tuple[float, ...] = _c(nonneg=True)
    dropout_durations_s: tuple[float, ...] = _c(positive=True)


@dataclass(frozen=True)
class Radio:
    """Radio link: one-way latency s, rate of the firmware's log stream Hz."""

    latency_s: float = _c(nonneg=True, hi=1.0)
    log_rate_hz: float = _c(lo=1.0, hi=100.0)


@dataclass(frozen=True)
class SimConfig:
    """The whole simulated world. ``source`` is the file it came from (not a YAML key)."""

    schema_version: int = _c(lo=SIM_SCHEMA_VERSION, hi=SIM_SCHEMA_VERSION)
    physics: Physics = _c()
    servo: ServoRealisation = _c()
    firmware: Firmware = _c()
    imu: Imu = _c()
    mocap: Mocap = _c()
    radio: Radio = _c()
    source: str = field(default='', compare=False, metadata={'internal': True})


def _cross_checks(cfg: SimConfig) -> None:
    m = cfg.mocap
    if len(m.dropout_starts_s) != len(m.dropout_durations_s):
        _fail('mocap.dropout_durations_s',
              f'{len(m.dropout_durations_s)} durations for {len(m.dropout_starts_s)} starts')
    f = cfg.firmware
    if f.motors_off_timeout_s <= f.setpoint_timeout_s:
        _fail('firmware.motors_off_timeout_s', 'must exceed firmware.setpoint_timeout_s')
    steps = 1.0 / (cfg.imu.rate_hz * cfg.physics.timestep_s)
    if abs(steps - round(steps)) > 1e-9:
        _fail('imu.rate_hz', f'must divide the physics rate {1.0 / cfg.physics.timestep_s} Hz')


def sim_config_from_mapping(data, *, source: str = '') -> SimConfig:
    """Build and validate a :class:`SimConfig` from an already-parsed YAML mapping."""
    if isinstance(data, dict) and isinstance(data.get('physics'), dict):
        gp = data['physics'].get('ground_plane')
        if gp is not None and not isinstance(gp, bool):
            _fail('physics.ground_plane', f'expected true or false, got {gp!r}')
        # The shared builder knows numbers, strings and tuples; booleans are checked above.
        data = merge(data, {'physics': {'ground_plane': int(bool(gp))}}) if gp is not None \
            else data
    cfg = _build(SimConfig, data, '')
    cfg = dataclasses.replace(cfg, physics=dataclasses.replace(
        cfg.physics, ground_plane=bool(cfg.physics.ground_plane)))
    _cross_checks(cfg)
    return dataclasses.replace(cfg, source=source)


def default_sim_config_path() -> Path:
    """``config/sim.yaml`` next to the installed (or source-tree) ``vehicle.yaml``."""
    return config_dir() / 'sim.yaml'


def load_sim_config(path: str | os.PathLike | None = None, *,
                    overrides: dict | None = None) -> SimConfig:
    """Load and validate the simulation parameters.

    Parameters
    ----------
    path : path-like, optional
        YAML file; default :func:`default_sim_config_path`.
    overrides : dict, optional
        Nested mapping merged over the file's content before validation
        (e.g. ``{'firmware': {'controller': 'geometric'}}``).
    """
    p = Path(path) if path is not None else default_sim_config_path()
    return load_yaml_config(p, sim_config_from_mapping, what='sim config', overrides=overrides)
