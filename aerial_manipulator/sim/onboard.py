"""The firmware's onboard state estimate: Mahony attitude filter and a CV Kalman position filter.

* :class:`MahonyFilter` — the Crazyflie's ``sensfusion6`` complementary filter: the gyro is
  integrated on the quaternion, and the angle between the measured specific force and the
  estimated "up" feeds back as a PI correction of the rate,
  ``ω_corr = ω + K_p e + K_i ∫e``, ``e = â × ẑ_B`` (â the normalised accelerometer). The
  biases in ``config/sim.yaml`` are the residuals after the firmware's start-up calibration
  (gyro averaged at rest, accelerometer levelled), which is why they are small.
  **Vicon attitude aiding** (:meth:`MahonyFilter.correct_attitude`, gain
  ``firmware.mocap_attitude_gain_1_s``): each received Vicon quaternion pulls the estimate
  along the body-frame rotation error ``e = 2 vec(q̂⁻¹ ⊗ q_vicon)`` by ``K_m Δt e``, as the
  Crazyflie's EKF fuses ``extpose``. Needed because on a multirotor the accelerometer measures
  (nearly) only the thrust direction: with the accelerometer alone a tilted, accelerating
  vehicle is believed level (measured here: 2.7° of error 1.5 s after a 5° pitch step at
  K_p = 0.4). The thesis used Vicon positions only; set the gain to 0 for that.
* :class:`CVKalman` — per world axis, state [position m, velocity m/s], driven by the
  accelerometer rotated to world minus gravity (process noise ``kalman_accel_noise_m_s2``,
  white acceleration) and corrected by each received Vicon position (noise
  ``kalman_position_noise_m``). Vicon latency is not compensated (the stock firmware does not).

Pure-Python scalars throughout: this runs at 1 kHz inside the simulator's hot path.
"""
from __future__ import annotations

import math


class MahonyFilter:
    """Attitude quaternion (x, y, z, w), body→world, from gyro (rad/s) + accel (m/s²), body."""

    def __init__(self, kp_1_s: float, ki_1_s2: float) -> None:
        self.kp, self.ki = kp_1_s, ki_1_s2
        self.reset()

    def reset(self, quat_xyzw=(0.0, 0.0, 0.0, 1.0)) -> None:
        """Restart at ``quat_xyzw`` with a zero integral."""
        x, y, z, w = quat_xyzw
        self.q = [w, x, y, z]
        self._i = [0.0, 0.0, 0.0]

    def update(self, gyro, accel, dt: float) -> None:
        """One filter step over ``dt`` s."""
        gx, gy, gz = gyro
        qw, qx, qy, qz = self.q
        i = self._i
        if self.kp != 0.0 or self.ki != 0.0 or i[0] or i[1] or i[2]:
            # (with zero gains and integral the correction adds exactly 0: skipped)
            gx, gy, gz = self._corrected_rates(gx, gy, gz, accel, dt)
        h = 0.5 * dt
        qw, qx, qy, qz = (qw - h * (qx * gx + qy * gy + qz * gz),
                          qx + h * (qw * gx + qy * gz - qz * gy),
                          qy + h * (qw * gy - qx * gz + qz * gx),
                          qz + h * (qw * gz + qx * gy - qy * gx))
        r = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.q = [qw * r, qx * r, qy * r, qz * r]

    def _corrected_rates(self, gx: float, gy: float, gz: float, accel, dt: float) -> tuple:
        """ω + K_p e + K_i ∫e with e = â × ẑ_B (no correction if the accel reads ~0)."""
        ax, ay, az = accel
        n = ax * ax + ay * ay + az * az
        if n <= 1e-6:
            return gx, gy, gz
        qw, qx, qy, qz = self.q
        r = 1.0 / math.sqrt(n)
        ax, ay, az = ax * r, ay * r, az * r
        # estimated world-up in the body frame: third row of R
        vx = 2.0 * (qx * qz - qw * qy)
        vy = 2.0 * (qw * qx + qy * qz)
        vz = qw * qw - qx * qx - qy * qy + qz * qz
        ex, ey, ez = ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx
        i = self._i
        if self.ki > 0.0:
            i[0] += self.ki * ex * dt
            i[1] += self.ki * ey * dt
            i[2] += self.ki * ez * dt
        return gx + (self.kp * ex + i[0]), gy + (self.kp * ey + i[1]), gz + (self.kp * ez + i[2])

    def correct_attitude(self, quat_xyzw, gain_dt: float) -> None:
        """Rotate the estimate toward a measured quaternion (x, y, z, w) by the fraction
        ``gain_dt`` (= K_m Δt, clamped to 1) of the body-frame rotation error."""
        w, x, y, z = self.q
        mx, my, mz, mw = quat_xyzw
        # e = q̂⁻¹ ⊗ q_m (Hamilton, w first), shortest way
        ew = w * mw + x * mx + y * my + z * mz
        ex = w * mx - x * mw - y * mz + z * my
        ey = w * my + x * mz - y * mw - z * mx
        ez = w * mz - x * my + y * mx - z * mw
        if ew < 0.0:
            ex, ey, ez = -ex, -ey, -ez
        # q ← q ⊗ (1, f·vec(e)): a rotation by the fraction f of the error angle 2·vec(e)
        f = gain_dt if gain_dt < 1.0 else 1.0
        dx, dy, dz = f * ex, f * ey, f * ez
        qw, qx, qy, qz = (w - x * dx - y * dy - z * dz, x + w * dx + y * dz - z * dy,
                          y + w * dy - x * dz + z * dx, z + w * dz + x * dy - y * dx)
        r = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.q = [qw * r, qx * r, qy * r, qz * r]

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        """Estimate, (x, y, z, w)."""
        w, x, y, z = self.q
        return x, y, z, w

    def euler(self) -> tuple[float, float, float]:
        """Estimate as ZYX Euler angles (roll, pitch, yaw), rad."""
        w, x, y, z = self.q
        roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        s = 2.0 * (w * y - z * x)
        pitch = math.asin(-1.0 if s < -1.0 else (1.0 if s > 1.0 else s))
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return roll, pitch, yaw

    def rotate_to_world(self, v) -> tuple[float, float, float]:
        """R v for a body-frame vector ``v``."""
        w, x, y, z = self.q
        vx, vy, vz = v
        return ((1 - 2 * (y * y + z * z)) * vx + 2 * (x * y - z * w) * vy + 2 * (x * z + y * w) * vz,
                2 * (x * y + z * w) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z - x * w) * vz,
                2 * (x * z - y * w) * vx + 2 * (y * z + x * w) * vy + (1 - 2 * (x * x + y * y)) * vz)


class CVKalman:
    """Three independent constant-velocity Kalman filters (x, y, z world), see module doc."""

    def __init__(self, accel_noise_m_s2: float, position_noise_m: float) -> None:
        self.qa = accel_noise_m_s2 ** 2
        self.rp = position_noise_m ** 2
        self.reset()

    def reset(self, position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0)) -> None:
        """Restart at ``position`` (m) and ``velocity`` (m/s), world, with 1 cm / 1 cm/s σ."""
        self.p = list(map(float, position))
        self.v = list(map(float, velocity))
        self.P = [[1e-4, 0.0, 1e-4] for _ in range(3)]   # per axis [Ppp, Ppv, Pvv]
        self._dt = None

    def predict(self, accel_world, dt: float) -> None:
        """Propagate by ``dt`` s with world acceleration (m/s², gravity removed)."""
        if dt != self._dt:
            q = self.qa
            self._dt = dt
            self._c = (0.5 * dt * dt, 0.25 * q * dt ** 4, 0.5 * q * dt ** 3, q * dt * dt)
        h2, q4, q3, q2 = self._c
        p, v, P = self.p, self.v, self.P
        a0, a1, a2 = accel_world
        p[0] += v[0] * dt + h2 * a0
        p[1] += v[1] * dt + h2 * a1
        p[2] += v[2] * dt + h2 * a2
        v[0] += a0 * dt
        v[1] += a1 * dt
        v[2] += a2 * dt
        for Pi in P:   # per axis [Ppp, Ppv, Pvv] of F P Fᵀ + Q
            pp, pv, vv = Pi
            Pi[0] = pp + dt * (2.0 * pv + dt * vv) + q4
            Pi[1] = pv + dt * vv + q3
            Pi[2] = vv + q2

    def correct(self, position) -> None:
        """Fuse one measured position (m, world)."""
        for i in range(3):
            pp, pv, vv = self.P[i]
            s = pp + self.rp
            kp, kv = pp / s, pv / s
            r = position[i] - self.p[i]
            self.p[i] += kp * r
            self.v[i] += kv * r
            self.P[i] = [(1.0 - kp) * pp, (1.0 - kp) * pv, vv - kv * pv]
