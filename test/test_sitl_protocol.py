"""The SITL wire protocol and motor curve (ROS-free, against closed forms), and the build's
refusals. No firmware runs here."""
from __future__ import annotations

import math
import struct

import pytest

from aerial_manipulator.crazyflie import sitl_build
from aerial_manipulator.crazyflie import sitl_protocol as sp
from aerial_manipulator.vehicle_config import load_vehicle_config


def test_imu_packet_layout_scale_and_rounding():
    # 1 g on z is 2048 LSB (32 g / 65536); 1 rad/s is 57.2958 °/s / 0.061035 = 938.7 LSB
    d = sp.encode_imu((0.0, 0.0, sp.STANDARD_GRAVITY), (1.0, -0.5, 0.0))
    assert len(d) == 14 and d[0] == 0x90 and d[1] == sp.TYPE_IMU
    ax, ay, az, gx, gy, gz = struct.unpack('<6h', d[2:])
    assert (ax, ay, az) == (0, 0, 2048)
    assert gx == round(math.degrees(1.0) / (4000.0 / 65536.0)) == 939
    assert gy == round(math.degrees(-0.5) / (4000.0 / 65536.0)) == -469 and gz == 0
    acc, gyro = sp.decode_imu(d)
    # quantisation: within half an LSB of the input
    assert acc[2] == pytest.approx(sp.STANDARD_GRAVITY, abs=0.5 * sp.ACC_G_PER_LSB * 9.81)
    assert gyro[0] == pytest.approx(1.0, abs=math.radians(0.5 * sp.GYRO_DEG_S_PER_LSB))


def test_imu_saturates_at_the_sensor_range_instead_of_wrapping():
    d = sp.encode_imu((0.0, 0.0, 40.0 * sp.STANDARD_GRAVITY), (-100.0, 0.0, 0.0))
    _, _, az, gx, _, _ = struct.unpack('<6h', d[2:])
    assert az == 32767 and gx == -32768            # ±16 g, ±2000 °/s


def test_barometer_is_the_standard_atmosphere():
    d = sp.encode_baro(1000.0)
    head, kind, p_hpa, temp, asl = struct.unpack('<BB3f', d)
    assert (head, kind, asl, temp) == (0x90, sp.TYPE_BARO, 1000.0, 15.0)
    assert p_hpa == pytest.approx(898.75, abs=0.05)             # ISA table at 1 km
    assert sp.pressure_hpa(0.0) == pytest.approx(1013.25)


def test_servo_pulses_read_back_as_the_commanded_angles():
    pwm = load_vehicle_config().servo_pwm
    d = struct.pack('<B2H', 0x91, 1500 + 143, 0)
    angles = sp.servo_angles(sp.decode_servos(d), pwm)
    # pulse = centre + gain · angle (servo_pwm): 143 µs at 286.5 µs/rad is 0.4991 rad
    assert angles[0] == pytest.approx(143 / pwm.gain_us_per_rad[0]) and angles[1] is None
    assert sp.decode_servos(sp.encode_motors((1, 2, 3, 4))) is None


def test_motor_datagram_round_trip_and_the_calibration_notice():
    assert sp.decode_motors(sp.encode_motors((0, 1, 65535, 30000))) == (0, 1, 65535, 30000)
    assert sp.decode_motors(bytes([0x90, 1])) is None         # "gyro bias found"
    assert sp.is_sim_packet(bytes([0x90, 1])) and not sp.is_sim_packet(bytes([0x5C, 3]))


@pytest.mark.parametrize('a, b', [(0.091492681, 0.067673604), (4.05, 0.0)])
def test_motor_curve_inverts_the_firmwares_duty_formula(a, b):
    """The firmware computes p = (−B + √(B² + 4 A f)) / 2A; thrust(count(f)) must be f."""
    curve = sp.MotorCurve(a, b)
    for f in (0.0, 0.01, 0.1, a + b):
        p = (-b + math.sqrt(b * b + 4 * a * f)) / (2 * a)
        assert curve.count(f) == pytest.approx(p * 65535)
        assert curve.thrust_n(curve.count(f)) == pytest.approx(f, abs=1e-12)
    assert curve.thrust_n(70000) == pytest.approx(a + b)         # duty clipped at 100 %


def test_vehicle_sysid_gives_full_speed_at_full_duty_and_hover_at_40_percent():
    vcfg = load_vehicle_config()
    q = vcfg.quadrotor
    sysid = sp.vehicle_sysid(vcfg)
    curve = sp.motor_curve(sysid)
    assert curve.thrust_n(65535) == pytest.approx(
        q.thrust_coefficient_n_per_rad2_s2 * q.rotor_speed_max_rad_s ** 2)
    assert sysid['thrustToTorque'] == pytest.approx(8.5e-3, rel=0.01)   # config comment
    # hover: p = √(m g / 4 / A), 0.40 for 0.264 kg and 4.05 N a rotor
    hover = curve.count(vcfg.total_mass_kg * 9.80665 / 4.0) / 65535
    assert hover == pytest.approx(math.sqrt(vcfg.total_mass_kg * 9.80665 / 4 / 4.05), rel=1e-3)
    assert 0.3 < hover < 0.5


def test_build_refuses_a_missing_archive_and_a_bad_app(tmp_path, monkeypatch):
    monkeypatch.setenv('AERIAL_MANIPULATOR_THIRD_PARTY', str(tmp_path))
    with pytest.raises(sitl_build.SitlBuildError, match='crazyflie-firmware-sitl-'):
        sitl_build.find_archive()
    assert 'crazyflie-firmware-sitl-' in sitl_build.unavailable_reason()
    with pytest.raises(sitl_build.SitlBuildError, match='has no sources.mk'):
        sitl_build.app_sources(tmp_path)


def test_build_key_follows_archive_sysid_and_app_files(tmp_path):
    archive = tmp_path / 'a.tar.gz'
    archive.write_bytes(b'x')
    app = tmp_path / 'app'
    (app / 'src').mkdir(parents=True)
    (app / 'sources.mk').write_text('AM_LAW_SOURCES := src/x.c\nAM_APP_SOURCES := src/y.c\n')
    (app / 'src' / 'x.c').write_text('int x;')
    (app / 'src' / 'y.c').write_text('int y;')
    assert [p.name for p in sitl_build.app_sources(app)] == [
        'x.c', 'y.c', sitl_build.SERVO_LINK_SOURCE.name]
    k0 = sitl_build.build_key(archive, None)
    k1 = sitl_build.build_key(archive, None, {'armLength': 0.09})
    k2 = sitl_build.build_key(archive, app, {'armLength': 0.09})
    (app / 'src' / 'x.c').write_text('int z;')
    k3 = sitl_build.build_key(archive, app, {'armLength': 0.09})
    k4 = sitl_build.build_key(archive, app, {'armLength': 0.09}, header='#define A 1')
    assert len({k0, k1, k2, k3, k4}) == 5
    assert sitl_build.build_key(archive, app, {'armLength': 0.09}) == k3
