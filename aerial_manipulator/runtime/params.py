"""Typed, ranged node parameters from a frozen dataclass; refusal with the key and the reason.

A node describes its parameters once, as a frozen dataclass whose fields carry a default,
a description and a range (:func:`param`). :func:`declare` turns each field into a statically
typed ROS parameter with a ``ParameterDescriptor`` (``floating_point_range`` /
``integer_range``, ``read_only``), validates every value that arrives from ``--params-file``
or ``-p`` *before* declaring (so the refusal names the key and says why), and installs an
on-set callback that refuses a bad runtime ``set_parameters`` with a reason and changes
nothing (ros2/demos ``set_parameters_callback.py`` style). Cross-parameter checks are the
dataclass' ``check()`` method, returning a reason or None.

An integer given for a double parameter (``-p real_time_factor:=0``, ``rate: 20`` in a
params file, a runtime ``set_parameters``) is taken as that double: DESIGN.md itself writes
``real_time_factor`` 0, and the conversion is exact. Every other type mismatch (a string,
a bool, a double for an integer) is refused.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.parameter import Parameter

from aerial_manipulator.errors import ConfigError

_TYPES = {float: Parameter.Type.DOUBLE, int: Parameter.Type.INTEGER,
          bool: Parameter.Type.BOOL, str: Parameter.Type.STRING}
_TYPE_WORDS = {Parameter.Type.DOUBLE: 'a double',
               Parameter.Type.INTEGER: 'an integer', Parameter.Type.BOOL: 'a bool',
               Parameter.Type.STRING: 'a string'}
# Overrides rclpy itself interprets; never "unknown".
IGNORED_PREFIXES = ('qos_overrides.',)


def param(default, description: str, *, lo: float | None = None, hi: float | None = None,
          choices: tuple[str, ...] = (), read_only: bool = False):
    """A dataclass field that is also a ROS parameter: default, description, range."""
    meta = {'description': description, 'lo': lo, 'hi': hi, 'choices': tuple(choices),
            'read_only': read_only}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class NodeParams:
    """Parameters every node of the graph has (subclass and add fields)."""

    vehicle_config: str = param(
        '', 'Path of the vehicle build YAML; empty = the package\'s config/vehicle.yaml.',
        read_only=True)
    diagnostics_period_s: float = param(1.0, 'Period of /diagnostics (node clock), s.',
                                        lo=0.05, hi=60.0)
    max_future_stamp_s: float = param(
        0.5, 'A header stamp further than this ahead of the node clock is rejected, s.',
        lo=0.0, hi=3600.0)
    log_throttle_s: float = param(2.0, 'Minimum interval between repeated warnings, s.',
                                  lo=0.0, hi=3600.0)

    def check(self) -> str | None:
        """Cross-parameter checks: return the reason a combination is refused, or None."""
        return None


def _spec(f: dataclasses.Field, tp) -> tuple[Parameter.Type, dict]:
    if tp not in _TYPES:
        raise TypeError(f'parameter {f.name}: unsupported type {tp!r}')
    return _TYPES[tp], dict(f.metadata)


def fields_of(cls) -> dict[str, tuple[dataclasses.Field, Parameter.Type, dict]]:
    """Name → (field, ROS type, metadata) of a parameter dataclass."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        ptype, meta = _spec(f, hints[f.name])
        out[f.name] = (f, ptype, meta)
    return out


def coerce(value, ptype: Parameter.Type):
    """An integer (not a bool) for a double parameter as that double; else ``value``."""
    if ptype == Parameter.Type.DOUBLE and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def value_problem(name: str, value, ptype: Parameter.Type, meta: dict) -> str | None:
    """Why ``value`` is not acceptable for parameter ``name``, or None."""
    got = Parameter.Type.from_parameter_value(value)
    if got != ptype:
        return (f'{name}: wrong type, expected {_TYPE_WORDS[ptype]}, got '
                f'{got.name.lower()} {value!r}')
    if ptype in (Parameter.Type.DOUBLE, Parameter.Type.INTEGER):
        if ptype == Parameter.Type.DOUBLE and not math.isfinite(value):
            return f'{name}: must be finite, got {value!r}'
        lo, hi = meta.get('lo'), meta.get('hi')
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            return f'{name}: out of range [{lo}, {hi}], got {value!r}'
    if ptype == Parameter.Type.STRING and meta.get('choices') and value not in meta['choices']:
        return f'{name}: must be one of {list(meta["choices"])}, got {value!r}'
    return None


def _descriptor(name: str, ptype: Parameter.Type, meta: dict) -> ParameterDescriptor:
    d = ParameterDescriptor(name=name, type=ptype.value, description=meta['description'],
                            read_only=meta['read_only'])
    lo, hi = meta.get('lo'), meta.get('hi')
    if ptype == Parameter.Type.DOUBLE and lo is not None and hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                     step=0.0)]
    if ptype == Parameter.Type.INTEGER and lo is not None and hi is not None:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    if meta.get('choices'):
        d.additional_constraints = f'one of {list(meta["choices"])}'
    return d


class ParameterSet:
    """Declares a parameter dataclass on a node and keeps ``.values`` (an instance) current.

    Parameters
    ----------
    node : rclpy.node.Node
    cls : type
        A frozen dataclass built from :func:`param` fields (subclass of :class:`NodeParams`).
    defaults : dict, optional
        Replacement defaults (e.g. the vehicle config's path), by name.
    on_change : callable, optional
        Called with the new instance after an accepted runtime change.

    Raises
    ------
    ConfigError
        A value from the parameter overrides is of the wrong type, out of range, not one of
        the choices, or the combination fails ``check()``; the message names the key.
    """

    def __init__(self, node, cls, *, defaults: dict | None = None, on_change=None) -> None:
        self._node = node
        self._cls = cls
        self._fields = fields_of(cls)
        self._on_change = on_change
        overrides = getattr(node, '_parameter_overrides', {})
        values = {}
        for name, (f, ptype, meta) in self._fields.items():
            value = (defaults or {}).get(name, f.default)
            if name in overrides:
                value = coerce(overrides[name].value, ptype)
                problem = value_problem(name, value, ptype, meta)
                if problem:
                    raise ConfigError(problem)
            values[name] = value
        self.values = cls(**values)
        reason = self.values.check()
        if reason:
            raise ConfigError(reason)
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        for name, (f, ptype, meta) in self._fields.items():
            # values[] already holds the (checked, coerced) override
            node.declare_parameter(name, values[name], _descriptor(name, ptype, meta),
                                   ignore_override=True)
        node.add_post_set_parameters_callback(self._post_set)

    @property
    def names(self) -> frozenset[str]:
        return frozenset(self._fields)

    def _pre_set(self, params: list[Parameter]) -> list[Parameter]:
        """Runtime sets: an integer for one of our double parameters becomes that double."""
        out = []
        for p in params:
            if p.name in self._fields:
                value = coerce(p.value, self._fields[p.name][1])
                if value is not p.value:
                    p = Parameter(p.name, Parameter.Type.DOUBLE, value)
            out.append(p)
        return out

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        mine = [p for p in params if p.name in self._fields]
        if not mine:
            return SetParametersResult(successful=True)
        changes = {}
        for p in mine:
            _, ptype, meta = self._fields[p.name]
            problem = value_problem(p.name, p.value, ptype, meta)
            if problem:
                return SetParametersResult(successful=False, reason=problem)
            changes[p.name] = p.value
        try:
            candidate = dataclasses.replace(self.values, **changes)
        except (TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        reason = candidate.check()
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        changes = {p.name: p.value for p in params if p.name in self._fields}
        if not changes:
            return
        new = dataclasses.replace(self.values, **changes)
        if new != self.values:
            self.values = new
            if self._on_change is not None:
                self._on_change(new)


def unknown_overrides(node, known: typing.Iterable[str]) -> list[str]:
    """Names in the node's parameter overrides that nothing declared (typos in YAML / -p)."""
    known = set(known) | set(node._parameters)
    return sorted(k for k in getattr(node, '_parameter_overrides', {})
                  if k not in known and not k.startswith(IGNORED_PREFIXES))
