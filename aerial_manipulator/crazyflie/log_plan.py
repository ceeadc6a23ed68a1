"""Which Crazyflie log variables the bridge reads, and how they are packed into log blocks.

A log block carries at most 26 data bytes and runs at a period of at least 10 ms, so the
bridge's variables are grouped (one group per quantity, whose values must come from the same
sample) and the groups packed into as few blocks as fit, first-fit by decreasing size.

Variables and units on the wire (what the vehicle logs)
-------------------------------------------------------
* ``gyro.x/y/z`` — body rates, **deg/s**, body frame (the stock firmware's gyro group).
* ``acc.x/y/z`` — specific force, **g** (9.80665 m/s²), body frame.
* ``stateEstimate.qx/qy/qz/qw`` — onboard attitude estimate, quaternion (x, y, z, w),
  body → world.
* ``amctl.*`` — the out-of-tree controller app (see
  :mod:`aerial_manipulator.crazyflie.appchannel_packet`), SI units: ``thrust`` N,
  ``mx/my/mz`` the commanded body moment N·m (augmentation included), ``rollRef/pitchRef/
  yawRef`` the attitude reference rad (pitch nose-down positive, as
  :mod:`aerial_manipulator.model.manipulator`), ``xI1*`` the rate integrators x_I1 rad,
  ``xI2*`` the attitude integrators x_I2 rad·s (thesis eq. 3.1); ``seq`` (uint16) the
  sequence number of the app-channel packet whose torque is in that tick's moment — the
  bridge sums feedforward and L1 into one packet, so only it knows the feedforward part,
  and it publishes that part of packet ``seq`` as ``control/feedforward_applied`` (the
  angular-acceleration estimator must subtract the feedforward *inside* the moment, not the
  latest one sent: through the link they differ by the round trip, and the difference
  re-opens the u_ff → θ̈̂ → u_ff loop).
* ``stateEstimate.x/y/z`` m and ``stateEstimate.vz`` m/s — the onboard position estimate
  and vertical velocity, world (what the vehicle flies on; the bridge lands from it when the
  pose feed is lost).
* ``pm.vbat`` — battery voltage, V.
* ``amapp.s1Us/s2Us`` (uint16) — the pulse, µs, the app drives each arm servo with: its
  servo command after its own clamps (``amapp.servoMaxRad``, the joint limits, the pulse
  range), the servos' acknowledgement of ``arm/command`` (the servos have no position
  feedback; ``bridge_node`` publishes it as ``arm/command_applied``).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from aerial_manipulator.checks import positive_scalar
from aerial_manipulator.crazyflie import protocol as p
from aerial_manipulator.errors import ConfigError


@dataclass(frozen=True)
class LogGroup:
    """Variables read together (``group.name`` each, fetched as ``fetch`` C type)."""

    key: str
    variables: tuple[str, ...]
    fetch: str = 'float'

    @property
    def size(self) -> int:
        fmt = p.LOG_TYPES[p.type_code(p.LOG_TYPES, self.fetch)][1]
        return len(self.variables) * struct.calcsize(fmt)


_AXES = ('Roll', 'Pitch', 'Yaw')
#: The fast groups (one sample per control period).
FAST_GROUPS = (
    LogGroup('gyro', ('gyro.x', 'gyro.y', 'gyro.z')),
    LogGroup('acc', ('acc.x', 'acc.y', 'acc.z')),
    LogGroup('quat', tuple(f'stateEstimate.q{c}' for c in 'xyzw')),
    LogGroup('moment', ('amctl.thrust', 'amctl.mx', 'amctl.my', 'amctl.mz')),
    LogGroup('attitude_ref', tuple(f'amctl.{a.lower()}Ref' for a in _AXES)),
    LogGroup('rate_integral', tuple(f'amctl.xI1{a}' for a in _AXES)),
    LogGroup('attitude_integral', tuple(f'amctl.xI2{a}' for a in _AXES)),
    LogGroup('app_seq', ('amctl.seq',), fetch='uint16_t'),
    LogGroup('estimate', tuple(f'stateEstimate.{n}' for n in ('x', 'y', 'z', 'vz'))),
)
#: The slow groups (battery and the like).
SLOW_GROUPS = (LogGroup('battery', ('pm.vbat',)),)
#: The app's servo pulses, in a block of their own (a firmware may lack ``pm``, not these).
SERVO_GROUPS = (LogGroup('servo_pulses', ('amapp.s1Us', 'amapp.s2Us'), fetch='uint16_t'),)


@dataclass(frozen=True)
class BlockPlan:
    """One log block: its name, period in ms, and the groups it carries."""

    name: str
    period_ms: int
    groups: tuple[LogGroup, ...]

    @property
    def size(self) -> int:
        return sum(g.size for g in self.groups)

    @property
    def variables(self) -> list[tuple[str, str]]:
        """(name, fetch type) pairs in block order."""
        return [(v, g.fetch) for g in self.groups for v in g.variables]


def plan_blocks(groups, *, period_ms: int, name: str,
                max_bytes: int = p.MAX_LOG_DATA) -> list[BlockPlan]:
    """Pack ``groups`` into log blocks of ≤ ``max_bytes`` bytes at ``period_ms`` (≥ 10 ms).

    First-fit decreasing: a group never straddles two blocks, so every group's values come
    from one sample. Raises ConfigError for a period below 10 ms or a group too large.
    """
    period = int(period_ms)
    if period < 10 or period > 2550:
        raise ConfigError(f'log period_ms must be in [10, 2550] ms, got {period_ms!r}')
    bins: list[list[LogGroup]] = []
    for g in sorted(groups, key=lambda g: -g.size):
        if g.size > max_bytes:
            raise ConfigError(f'log group {g.key!r} is {g.size} bytes, a block holds {max_bytes}')
        for b in bins:
            if sum(x.size for x in b) + g.size <= max_bytes:
                b.append(g)
                break
        else:
            bins.append([g])
    return [BlockPlan(f'{name}{i}', period, tuple(b)) for i, b in enumerate(bins)]


#: Fast groups only the PI baseline owns (x_I1, x_I2): not logged under another controller.
PI_ONLY_GROUPS = ('rate_integral', 'attitude_integral')
CONTROLLERS = ('pi', 'geometric')


def bridge_plan(*, rate_hz: float = 100.0, battery_rate_hz: float = 2.0,
                controller: str = 'pi', servo_rate_hz: float = 10.0) -> list[BlockPlan]:
    """The bridge's blocks: the fast groups at ``rate_hz`` (without :data:`PI_ONLY_GROUPS`
    unless ``controller`` is ``'pi'``), the battery at ``battery_rate_hz``, the servo pulses
    at ``servo_rate_hz``."""
    if controller not in CONTROLLERS:
        raise ConfigError(f'controller must be one of {list(CONTROLLERS)}, got {controller!r}')
    fast = int(round(1000.0 / positive_scalar('rate_hz', rate_hz)))
    slow = int(round(1000.0 / positive_scalar('battery_rate_hz', battery_rate_hz)))
    groups = tuple(g for g in FAST_GROUPS if controller == 'pi' or g.key not in PI_ONLY_GROUPS)
    servo = int(round(1000.0 / positive_scalar('servo_rate_hz', servo_rate_hz)))
    return (plan_blocks(groups, period_ms=fast, name='fast')
            + plan_blocks(SLOW_GROUPS, period_ms=slow, name='slow')
            + plan_blocks(SERVO_GROUPS, period_ms=servo, name='slow_servo'))
