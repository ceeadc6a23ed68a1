"""The SITL firmware's wire protocol with its physics process, and its motor curve.

The SITL build of the Crazyflie firmware (:mod:`~aerial_manipulator.crazyflie.sitl_build`)
is a UDP client of the physics. One CRTP packet per datagram, header byte
``port << 4 | channel``:

* **handshake**: the firmware sends the single byte ``0xF3`` until the physics answers the
  same byte; only then does it start its tasks.
* **sensors**, physics → firmware, CRTP port 9 channel 0, first payload byte the type:
  type 0 = accelerometer then gyro, 6 × int16 little-endian, ``32/65536`` g and
  ``4000/65536`` °/s per LSB (the MPU's ±16 g / ±2000 °/s ranges), body frame (x forward,
  y left, z up; the accelerometer reads specific force, +1 g on z at rest). Each such packet
  releases one stabilizer step (its loop runs at the IMU's rate, 1 kHz). Type 2 =
  barometer, 3 × float32: pressure hPa, temperature °C, altitude above sea level m.
* **motors**, firmware → physics, port 9 channel 0, 4 × uint16 (M1..M4: front-right,
  back-right, back-left, front-left — the order of :mod:`aerial_manipulator.model.mixing`),
  each a PWM duty ``count/65535``. A one-byte port-9 packet reports that the gyro bias was
  found (calibration done).
* **servos**, firmware → physics, port 9 channel 1 (the hub's SITL build of the app:
  ``sitl_app/am_servo_pwm_sitl_link.c``), 2 × uint16: the two servo pulses, µs, 0 = not
  commanded yet; :func:`servo_angles` reads them back with the pulse law of ``servo_pwm``.
* everything else is CRTP to and from the ground, which the physics relays to cflib.

Motor curve
-----------
The fork's power distribution (``power_distribution_sitl.c``) mixes a force/torque command
into four rotor forces and turns each into a duty by inverting ``f = A p² + B p`` (p the duty
in [0, 1]; ``quadSysId.pwmToThrustA/B``); a legacy controller's counts go out as the duty
itself. A motor has one curve whatever computed its duty, so the physics turns every duty into
thrust with :class:`MotorCurve` and into the squared rotor speed ``u = f / k_F`` the plant
takes. :func:`vehicle_sysid` gives the curve and geometry of this vehicle (the fork's defaults
describe a 27 g cf2), ``A = k_F ω_max²`` and ``B = 0``: full duty is full rotor speed and
thrust is quadratic in speed (thesis 2.1.4), with ``thrustToTorque = k_Q / k_F`` and
``armLength`` the centre-to-rotor distance (the fork mixes roll/pitch with ``armLength/√2``,
the X layout of the mixer here).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

HANDSHAKE = b'\xf3'
SIM_PORT = 9
SIM_HEADER = SIM_PORT << 4                  # channel 0
TYPE_IMU, TYPE_MAG, TYPE_BARO = 0, 1, 2
ACC_G_PER_LSB = 32.0 / 65536.0
GYRO_DEG_S_PER_LSB = 4000.0 / 65536.0
STANDARD_GRAVITY = 9.80665                   # m/s² per g, the sensor's unit
PWM_MAX = 65535
_IMU = struct.Struct('<BB6h')
_BARO = struct.Struct('<BB3f')
_MOTORS = struct.Struct('<B4H')
_SERVOS = struct.Struct('<B2H')
SERVO_HEADER = SIM_HEADER | 1


def _lsb(value: float, per_lsb: float) -> int:
    """``value`` in LSB, rounded to nearest and saturated to int16 as the sensor does."""
    n = round(value / per_lsb)
    return -32768 if n < -32768 else (32767 if n > 32767 else n)


def encode_imu(accel_m_s2, gyro_rad_s) -> bytes:
    """The type-0 sensor datagram: specific force (3,) m/s² and body rates (3,) rad/s,
    body frame, quantised to the LSBs of the module docstring."""
    a = [_lsb(v / STANDARD_GRAVITY, ACC_G_PER_LSB) for v in accel_m_s2]
    g = [_lsb(math.degrees(v), GYRO_DEG_S_PER_LSB) for v in gyro_rad_s]
    return _IMU.pack(SIM_HEADER, TYPE_IMU, *a, *g)


def decode_imu(datagram: bytes) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Inverse of :func:`encode_imu` up to quantisation: (accel m/s², gyro rad/s)."""
    _, kind, *v = _IMU.unpack(datagram)
    if kind != TYPE_IMU:
        raise ValueError(f'sensor type {kind} is not the IMU ({TYPE_IMU})')
    return (tuple(x * ACC_G_PER_LSB * STANDARD_GRAVITY for x in v[:3]),
            tuple(math.radians(x * GYRO_DEG_S_PER_LSB) for x in v[3:]))


def pressure_hpa(altitude_m: float) -> float:
    """International Standard Atmosphere (troposphere) pressure at ``altitude_m``, hPa:
    ``p = 1013.25 (1 − 2.25577e-5 h)^5.25588``."""
    return 1013.25 * (1.0 - 2.25577e-5 * altitude_m) ** 5.25588


def encode_baro(altitude_m: float, temperature_c: float = 15.0) -> bytes:
    """The type-2 sensor datagram for a barometer at ``altitude_m`` above sea level."""
    return _BARO.pack(SIM_HEADER, TYPE_BARO, pressure_hpa(altitude_m), temperature_c,
                      altitude_m)


def is_sim_packet(datagram: bytes) -> bool:
    """True for a port-9 datagram (sensors/motors), False for CRTP meant for the ground."""
    return len(datagram) >= 1 and datagram[0] >> 4 == SIM_PORT


def decode_motors(datagram: bytes) -> tuple[int, int, int, int] | None:
    """The four motor duties (counts 0…65535, M1..M4) of a motor datagram, or None when the
    datagram is another port-9 packet (the one-byte calibration notice)."""
    if len(datagram) != _MOTORS.size or not is_sim_packet(datagram):
        return None
    return _MOTORS.unpack(datagram)[1:]


def decode_servos(datagram: bytes) -> tuple[int, int] | None:
    """The two servo pulses (µs) of a servo datagram, or None for any other datagram."""
    if len(datagram) != _SERVOS.size or datagram[0] != SERVO_HEADER:
        return None
    return _SERVOS.unpack(datagram)[1:]


def servo_angles(pulses_us, servo_pwm) -> list[float | None]:
    """Commanded body-relative servo angles, rad, from the pulses: the inverse of
    ``pulse = centre + gain · angle`` (``servo_pwm`` of the vehicle config); None for a
    servo whose pulse is 0 (not commanded yet)."""
    return [None if us == 0 else (us - c) / g for us, c, g in
            zip(pulses_us, servo_pwm.centre_us, servo_pwm.gain_us_per_rad)]


def encode_motors(counts) -> bytes:
    """A motor datagram as the firmware sends it (for tests and tools)."""
    return _MOTORS.pack(SIM_HEADER, *(int(c) for c in counts))


@dataclass(frozen=True)
class MotorCurve:
    """Rotor force of a PWM duty, ``f = A p² + B p`` N with ``p = count / 65535``."""

    a_n: float
    b_n: float

    def thrust_n(self, count: float) -> float:
        p = min(max(float(count), 0.0), PWM_MAX) / PWM_MAX
        return self.a_n * p * p + self.b_n * p

    def count(self, thrust_n: float) -> float:
        """The duty (counts) the firmware's inversion computes for ``thrust_n`` (≥ 0)."""
        f = max(float(thrust_n), 0.0)
        if self.a_n == 0.0:
            return f / self.b_n * PWM_MAX
        b = self.b_n
        return (-b + math.sqrt(b * b + 4.0 * self.a_n * f)) / (2.0 * self.a_n) * PWM_MAX


def vehicle_sysid(vcfg) -> dict[str, float]:
    """``quadSysId`` values describing this vehicle (module docstring): names as in the
    firmware, SI units."""
    q = vcfg.quadrotor
    return {'armLength': q.arm_length_m,
            'thrustToTorque': q.torque_coefficient_nm_per_rad2_s2
            / q.thrust_coefficient_n_per_rad2_s2,
            'pwmToThrustA': q.thrust_coefficient_n_per_rad2_s2 * q.rotor_speed_max_rad_s ** 2,
            'pwmToThrustB': 0.0}


def motor_curve(sysid: dict[str, float]) -> MotorCurve:
    return MotorCurve(sysid['pwmToThrustA'], sysid['pwmToThrustB'])
