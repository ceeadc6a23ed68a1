"""The vehicle and arm as a URDF, generated from the vehicle build (``config/vehicle.yaml``).

For robot_state_publisher and rviz on a full ROS install, and for ``live_view``'s 3D scene.
The installed copy is ``share/aerial_manipulator/urdf/aerial_manipulator.urdf``; it is this
module's output for the package's own config (``python -m aerial_manipulator.lab.urdf``
writes it, a test keeps the two equal).

Links and joints (frames as DESIGN.md: ``base_link`` x forward, y left, z up, origin at the
quadrotor's centre of mass; SI units):

* ``base_link``: the quadrotor (``quadrotor.mass_kg``, ``inertia_kg_m2`` as the full tensor,
  I_xz with the sign :meth:`~aerial_manipulator.vehicle_config.Inertia.matrix` gives it).
* ``servos`` (fixed at joint A = ``manipulator.base_offset_m``): both servos as one point mass.
* ``link1`` on revolute ``joint1`` at A, axis +y: angle α body-relative, 0 hanging straight
  down, positive about +y (backward), as :mod:`aerial_manipulator.model.manipulator`. Its
  centre of mass is ``com_distance_m`` down the link, inertia ``inertia_com_kg_m2`` about the
  hinge-parallel axes through it.
* ``link2_base`` on ``link2_level`` at B (``link1.length_m`` down link 1): a revolute joint
  that mimics ``joint1`` with multiplier −1, so this frame keeps the airframe's orientation.
  Link 2 is cable-driven from a servo on the airframe; its servo angle is body-relative.
* ``link2`` on revolute ``joint2`` at B, axis +y: angle β body-relative (not relative to
  link 1), so ``arm/joint_states`` (names ``joint1``, ``joint2``, body-relative) drives the
  model as it is published.
* ``payload`` (fixed at link 2's tip, ``link2.length_m`` from B): the modelled payload
  (``manipulator.modelled_payload_kg``); no inertial when it is zero.

Joint limits are the config's servo travel (``joint1_limits_rad``, ``joint2_limits_rad``),
effort the servo's ``torque_limit_nm``, velocity its top speed T_c / k_vis (thesis 2.2.1).
The links' inertia about their own axis is a negligible 1e-9 kg·m² (they are modelled as
rods); the mimic joint and the servos' point mass carry none either.
"""
from __future__ import annotations

import sys
from pathlib import Path
from xml.sax.saxutils import quoteattr

from aerial_manipulator.vehicle_config import config_dir, load_vehicle_config

ROBOT_NAME = 'aerial_manipulator'
URDF_NAME = 'aerial_manipulator.urdf'
ROD_AXIAL_INERTIA = 1e-9   # kg·m², the rods' inertia about their own axis
POINT_INERTIA = 1e-12      # kg·m², keeps a point mass' tensor positive for parsers
JOINTS = ('joint1', 'joint2')


def _f(*v: float) -> str:
    return ' '.join(repr(float(x)) for x in v)


def _inertial(mass: float, xyz, tensor) -> str:
    (ixx, ixy, ixz), (_, iyy, iyz), (_, _, izz) = tensor
    return (f'    <inertial>\n      <origin xyz="{_f(*xyz)}" rpy="0 0 0"/>\n'
            f'      <mass value="{float(mass)!r}"/>\n'
            f'      <inertia ixx="{float(ixx)!r}" ixy="{float(ixy)!r}" ixz="{float(ixz)!r}" '
            f'iyy="{float(iyy)!r}" iyz="{float(iyz)!r}" izz="{float(izz)!r}"/>\n'
            f'    </inertial>\n')


def _visual(geometry: str, xyz=(0.0, 0.0, 0.0), rgba=(0.3, 0.3, 0.8, 1.0), name='') -> str:
    return (f'    <visual>\n      <origin xyz="{_f(*xyz)}" rpy="0 0 0"/>\n'
            f'      <geometry>{geometry}</geometry>\n'
            f'      <material name={quoteattr(name or "grey")}><color rgba="{_f(*rgba)}"/>'
            f'</material>\n    </visual>\n')


def _link(name: str, body: str = '') -> str:
    return f'  <link name={quoteattr(name)}>\n{body}  </link>\n'


def _joint(name: str, kind: str, parent: str, child: str, xyz, extra: str = '') -> str:
    return (f'  <joint name={quoteattr(name)} type="{kind}">\n'
            f'    <parent link={quoteattr(parent)}/>\n    <child link={quoteattr(child)}/>\n'
            f'    <origin xyz="{_f(*xyz)}" rpy="0 0 0"/>\n{extra}  </joint>\n')


def _rod_link(name: str, link, radius: float, rgba) -> str:
    j = link.inertia_com_kg_m2
    tensor = ((j, 0.0, 0.0), (0.0, j, 0.0), (0.0, 0.0, ROD_AXIAL_INERTIA))
    body = _inertial(link.mass_kg, (0.0, 0.0, -link.com_distance_m), tensor)
    body += _visual(f'<cylinder radius="{radius!r}" length="{link.length_m!r}"/>',
                    (0.0, 0.0, -link.length_m / 2.0), rgba, f'{name}_colour')
    return _link(name, body)


def _airframe(q) -> str:
    tensor = q.inertia_kg_m2.matrix().tolist()
    body = _inertial(q.mass_kg, (0.0, 0.0, 0.0), tensor)
    body += _visual(f'<box size="{_f(2 * q.arm_length_m, 2 * q.arm_length_m, 0.024)}"/>',
                    rgba=(0.3, 0.3, 0.8, 1.0), name='airframe_colour')
    return _link('base_link', body)


def build_urdf(cfg) -> str:
    """The URDF text of the vehicle build ``cfg`` (a VehicleConfig; module docstring)."""
    q, m, s = cfg.quadrotor, cfg.manipulator, cfg.servo
    a = m.base_offset_m
    velocity = s.control_saturation_rad_s2 / s.k_vis_1_s
    point = ((POINT_INERTIA, 0.0, 0.0), (0.0, POINT_INERTIA, 0.0), (0.0, 0.0, POINT_INERTIA))

    def limit(lo_hi) -> str:
        lo, hi = lo_hi
        return (f'    <axis xyz="0 1 0"/>\n    <limit lower="{float(lo)!r}" upper="{float(hi)!r}" '
                f'effort="{s.torque_limit_nm!r}" velocity="{velocity!r}"/>\n')

    payload_body = (_inertial(m.modelled_payload_kg, (0.0, 0.0, 0.0), point)
                    if m.modelled_payload_kg > 0.0 else '')
    payload_body += _visual('<sphere radius="0.012"/>', rgba=(0.9, 0.5, 0.1, 1.0),
                            name='payload_colour')
    parts = [
        f'<?xml version="1.0"?>\n<!-- Generated by aerial_manipulator.lab.urdf from '
        f'{Path(cfg.source).name or "the vehicle config"}; do not edit. -->\n'
        f'<robot name="{ROBOT_NAME}">\n',
        _airframe(q),
        _link('servos', _inertial(m.servo_mass_kg, (0.0, 0.0, 0.0), point)
              if m.servo_mass_kg > 0.0 else ''),
        _joint('servo_mount', 'fixed', 'base_link', 'servos', (a.x, 0.0, a.z)),
        _rod_link('link1', m.link1, 0.006, (0.2, 0.7, 0.3, 1.0)),
        _joint('joint1', 'revolute', 'servos', 'link1', (0.0, 0.0, 0.0),
               limit(m.joint1_limits_rad)),
        _link('link2_base'),
        _joint('link2_level', 'revolute', 'link1', 'link2_base', (0.0, 0.0, -m.link1.length_m),
               '    <axis xyz="0 1 0"/>\n    <limit lower="-3.14159" upper="3.14159" '
               'effort="0" velocity="100"/>\n'
               '    <mimic joint="joint1" multiplier="-1" offset="0"/>\n'),
        _rod_link('link2', m.link2, 0.005, (0.8, 0.7, 0.2, 1.0)),
        _joint('joint2', 'revolute', 'link2_base', 'link2', (0.0, 0.0, 0.0),
               limit(m.joint2_limits_rad)),
        _link('payload', payload_body),
        _joint('payload_mount', 'fixed', 'link2', 'payload', (0.0, 0.0, -m.link2.length_m)),
        '</robot>\n',
    ]
    return ''.join(parts)


def installed_urdf_path() -> Path:
    """The URDF shipped with the package: ``share/aerial_manipulator/urdf/`` when installed,
    else ``urdf/`` of the source tree (beside ``config/``)."""
    return config_dir().parent / 'urdf' / URDF_NAME


def main(argv: list[str] | None = None) -> int:
    """``python -m aerial_manipulator.lab.urdf [VEHICLE_YAML]``: the URDF on stdout."""
    argv = sys.argv[1:] if argv is None else argv
    cfg = load_vehicle_config(argv[0] if argv else None)
    sys.stdout.write(build_urdf(cfg))
    return 0


if __name__ == '__main__':
    sys.exit(main())
