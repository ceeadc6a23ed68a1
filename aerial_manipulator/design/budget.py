"""Thrust, throttle and flight-time budget of the build (thesis 4.1).

Thrust-to-weight is ``4 k_F ω_max² / (m g)``; hover needs ``T_i = m g / 4`` per rotor, i.e. a
fraction ``1 / (T/W)`` of full thrust and, since ``f = k_F ω²``, a fraction
``sqrt(1 / (T/W))`` of full rotor speed (an ESC's throttle is closer to the latter: the
thesis' "throttle above 2/3 only in bursts" for MT-1306 motors on 3S reads as speed).

Hover power model (:class:`PowerModel`; every number is an ASSUMPTION stated there):
momentum theory gives the ideal induced power of a rotor of disc area A in air of density ρ,

.. math:: P_{ideal} = \\frac{T_i^{3/2}}{\\sqrt{2 ρ A}}

the figure of merit FM = P_ideal / P_shaft folds in profile drag, tip loss and swirl, and
motor and ESC efficiencies take shaft power back to the battery:

.. math:: P_{batt} = \\frac{4 P_{ideal}}{FM \\, η_{motor} \\, η_{ESC}} + P_{avionics}

Flight time = usable battery energy / P_batt, with the energy
``capacity × nominal voltage × usable_fraction`` from the config (800 mAh, 3S 11.1 V, 0.8).
Voltage sag and the rise of induced power as the pack's voltage falls are not modelled.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from aerial_manipulator.checks import finite_scalar
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import GRAVITY_M_S2

#: Thesis 4.1.4: "approximately 10 minutes at a steady hover".
THESIS_FLIGHT_TIME_S = 600.0
#: Thesis 4.1: "thrust-to-weight ratio greater than 7 before the addition of a manipulator".
THESIS_MIN_THRUST_TO_WEIGHT = 7.0


@dataclass(frozen=True)
class PowerModel:
    """Hover-power assumptions (none of these is in the thesis except the prop size and C rate).

    air_density_kg_m3 : ISA sea level, 1.225 (an indoor lab near sea level).
    prop_diameter_m : 5-inch (127 mm) props, thesis 4.1.3 (5x3, 3-blade carbon).
    figure_of_merit : 0.45. Small rotors at low Reynolds number reach FM ≈ 0.4–0.6; a
        3-blade 5x3 prop at light hover load sits at the low end.
    motor_efficiency : 0.65. A 13 mm-stator outrunner (MT-1306) at ~15–20 % of its rated
        power runs ~60–70 % efficient (copper and iron losses dominate at light load).
    esc_efficiency : 0.92, typical of small BLHeli-class ESCs.
    avionics_power_w : 1.0 W: Crazyflie 2.0 with the Bigquad deck (~0.3–0.5 W) plus the two
        servos holding the arm (~0.5 W).
    battery_c_rating : 40 C, thesis 4.1.4 (max continuous current = C × capacity).
    """

    air_density_kg_m3: float = 1.225
    prop_diameter_m: float = 0.127
    figure_of_merit: float = 0.45
    motor_efficiency: float = 0.65
    esc_efficiency: float = 0.92
    avionics_power_w: float = 1.0
    battery_c_rating: float = 40.0

    def __post_init__(self) -> None:
        for name in ('air_density_kg_m3', 'prop_diameter_m', 'battery_c_rating'):
            if not finite_scalar(name, getattr(self, name)) > 0.0:
                raise InputError(f'{name} must be > 0, got {getattr(self, name)!r}')
        for name in ('figure_of_merit', 'motor_efficiency', 'esc_efficiency'):
            v = finite_scalar(name, getattr(self, name))
            if not 0.0 < v <= 1.0:
                raise InputError(f'{name} must be in (0, 1], got {v!r}')
        if finite_scalar('avionics_power_w', self.avionics_power_w) < 0.0:
            raise InputError(f'avionics_power_w must be >= 0, got {self.avionics_power_w!r}')

    @property
    def disc_area_m2(self) -> float:
        """Rotor disc area A = π D² / 4, m²."""
        return math.pi * self.prop_diameter_m ** 2 / 4.0

    @property
    def efficiency(self) -> float:
        """FM × η_motor × η_ESC: ideal induced power over battery power (rotors only)."""
        return self.figure_of_merit * self.motor_efficiency * self.esc_efficiency

    def ideal_power_w(self, rotor_thrust_n: float) -> float:
        """Momentum-theory induced power of one rotor in hover, W."""
        t = finite_scalar('rotor_thrust_n', rotor_thrust_n)
        if t < 0.0:
            raise InputError(f'rotor_thrust_n must be >= 0, got {t!r}')
        return t ** 1.5 / math.sqrt(2.0 * self.air_density_kg_m3 * self.disc_area_m2)

    def battery_power_w(self, total_thrust_n: float, n_rotors: int = 4) -> float:
        """Power drawn from the battery to give ``total_thrust_n`` (N) in hover, W."""
        per_rotor = finite_scalar('total_thrust_n', total_thrust_n) / n_rotors
        return n_rotors * self.ideal_power_w(per_rotor) / self.efficiency + self.avionics_power_w


@dataclass(frozen=True)
class BudgetCase:
    """One loading of the vehicle. Mass kg, thrust N, speeds rad/s, power W, current A, time s."""

    name: str
    mass_kg: float
    thrust_to_weight: float
    hover_thrust_fraction: float
    hover_speed_fraction: float
    hover_rotor_speed_rad_s: float
    ideal_power_w: float
    battery_power_w: float
    battery_current_a: float
    flight_time_s: float


@dataclass(frozen=True)
class VehicleBudget:
    """Budget of the build: the loadings, plus full-thrust draw against the battery's C rate."""

    cases: tuple[BudgetCase, ...]
    max_thrust_n: float
    usable_energy_j: float
    full_thrust_current_a: float
    battery_max_current_a: float
    power_model: PowerModel

    def case(self, name_start: str) -> BudgetCase:
        """The first case whose name starts with ``name_start``."""
        for c in self.cases:
            if c.name.startswith(name_start):
                return c
        raise KeyError(name_start)


def _case(name: str, mass_kg: float, cfg, power: PowerModel, energy_j: float) -> BudgetCase:
    q = cfg.quadrotor
    t_max = 4.0 * q.max_rotor_thrust_n
    weight = mass_kg * GRAVITY_M_S2
    frac = weight / t_max
    p_batt = power.battery_power_w(weight)
    return BudgetCase(name, mass_kg, t_max / weight, frac, math.sqrt(frac),
                      q.rotor_speed_max_rad_s * math.sqrt(frac),
                      4.0 * power.ideal_power_w(weight / 4.0), p_batt,
                      p_batt / q.battery.nominal_voltage_v, energy_j / p_batt)


def compute_budget(cfg, *, payload_kg: float, power: PowerModel | None = None) -> VehicleBudget:
    """Budget for the airframe alone, with the arm, and with the arm and ``payload_kg`` (kg)."""
    mp = finite_scalar('payload_kg', payload_kg)
    if mp < 0.0:
        raise InputError(f'payload_kg must be >= 0, got {mp!r}')
    power = power or PowerModel()
    q, m = cfg.quadrotor, cfg.manipulator
    b = q.battery
    energy = b.capacity_mah * 3.6 * b.nominal_voltage_v * b.usable_fraction   # mAh·V → J
    with_arm = q.mass_kg + m.servo_mass_kg + m.link1.mass_kg + m.link2.mass_kg
    cases = (_case('airframe alone (no arm)', q.mass_kg, cfg, power, energy),
             _case('with arm', with_arm, cfg, power, energy),
             _case(f'with arm + {mp * 1e3:.0f} g payload', with_arm + mp, cfg, power, energy))
    t_max = 4.0 * q.max_rotor_thrust_n
    full = power.battery_power_w(t_max) / b.nominal_voltage_v
    return VehicleBudget(cases, t_max, energy, full,
                         power.battery_c_rating * b.capacity_mah / 1000.0, power)


def budget_markdown(budget: VehicleBudget) -> str:
    """The budget as a Markdown table with the comparison to the thesis."""
    p = budget.power_model
    rows = ['| loading | mass (g) | T/W | hover thrust (% max) | hover speed (% max) '
            '| battery power (W) | current (A) | flight time (min) |',
            '|---|---:|---:|---:|---:|---:|---:|---:|']
    for c in budget.cases:
        rows.append(f'| {c.name} | {c.mass_kg * 1e3:.0f} | {c.thrust_to_weight:.2f} '
                    f'| {100 * c.hover_thrust_fraction:.1f} | {100 * c.hover_speed_fraction:.1f} '
                    f'| {c.battery_power_w:.1f} | {c.battery_current_a:.2f} '
                    f'| {c.flight_time_s / 60.0:.1f} |')
    alone, arm = budget.cases[0], budget.cases[1]
    notes = [
        '',
        f'Max thrust {budget.max_thrust_n:.2f} N ({budget.max_thrust_n / GRAVITY_M_S2:.3f} kgf); '
        f'usable energy {budget.usable_energy_j / 3600.0:.2f} Wh.',
        f'Thesis 4.1: T/W > {THESIS_MIN_THRUST_TO_WEIGHT:.0f} before the manipulator — here '
        f'{alone.thrust_to_weight:.2f}.',
        f'Thesis 4.1.4: ~{THESIS_FLIGHT_TIME_S / 60:.0f} min at a steady hover — here '
        f'{alone.flight_time_s / 60:.1f} min without the arm '
        f'({alone.flight_time_s / THESIS_FLIGHT_TIME_S - 1:+.0%}), '
        f'{arm.flight_time_s / 60:.1f} min with it '
        f'({arm.flight_time_s / THESIS_FLIGHT_TIME_S - 1:+.0%}).',
        f'Power model: momentum theory, 5-inch discs (A = {p.disc_area_m2 * 1e4:.1f} cm²), '
        f'rho {p.air_density_kg_m3} kg/m³, FM {p.figure_of_merit}, motor {p.motor_efficiency}, '
        f'ESC {p.esc_efficiency} (overall {p.efficiency:.3f}), avionics {p.avionics_power_w} W. '
        'Flight time scales with the overall efficiency: FM 0.4–0.6 alone spans '
        f'{_time_at(budget, arm, 0.4) / 60:.1f}–{_time_at(budget, arm, 0.6) / 60:.1f} min '
        'with the arm.',
        f'Full thrust would draw ~{budget.full_thrust_current_a:.0f} A by the same model, against '
        f'{budget.battery_max_current_a:.0f} A continuous for the 40 C pack: full throttle is for '
        'bursts only, as the thesis says of 3S on these motors.',
    ]
    return '\n'.join(rows + notes) + '\n'


def _time_at(budget: VehicleBudget, case: BudgetCase, fm: float) -> float:
    p = budget.power_model
    rotor = case.battery_power_w - p.avionics_power_w
    return budget.usable_energy_j / (rotor * p.figure_of_merit / fm + p.avionics_power_w)
