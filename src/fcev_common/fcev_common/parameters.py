"""Declare a node's parameters once, with descriptors, and read them validated."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node

__all__ = ['ConfigError', 'Param', 'declare', 'describe', 'model_params', 'set_values']

_TYPES = (float, int, str, bool)


class ConfigError(Exception):
    """A node's configuration is invalid; the message names the parameter and the range."""


@dataclass(frozen=True)
class Param:
    """One parameter of a node.

    Attributes
    ----------
    name : str
        Parameter name (dotted for nested YAML keys).
    default : bool | int | float | str | list
        Default value; its type is the parameter's type.
    description : str
        What it is; the unit in brackets, e.g. ``"Step period [s]."``.
    low, high : float | None
        Inclusive range for numbers.
    choices : tuple | None
        Allowed values for strings.
    read_only : bool
        True for structure (topics, step period): set at start only.
    kind : type | None
        Type of a parameter without a default (``default=None``): ``float``, ``int``,
        ``str`` or ``bool``; its value is ``None`` unless the user sets it.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple | None = None
    read_only: bool = True
    kind: type | None = None

    def value_type(self) -> type:
        return type(self.default) if self.default is not None else self.kind

    def allowed(self) -> str:
        if self.choices is not None:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        if self.low is not None or self.high is not None:
            lo = '-inf' if self.low is None else f'{self.low:g}'
            hi = 'inf' if self.high is None else f'{self.high:g}'
            return f'in [{lo}, {hi}]'
        return f'a {self.value_type().__name__}'

    def descriptor(self) -> ParameterDescriptor:
        desc = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.choices is not None:
            desc.additional_constraints = 'one of: ' + ', '.join(map(str, self.choices))
        kind = self.value_type()
        if kind is bool:
            return desc
        if kind is int and (self.low is not None or self.high is not None):
            desc.integer_range = [IntegerRange(
                from_value=int(self.low if self.low is not None else -2**63),
                to_value=int(self.high if self.high is not None else 2**63 - 1), step=0)]
        elif kind is float and (self.low is not None or self.high is not None):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(self.low if self.low is not None else -1e308),
                to_value=float(self.high if self.high is not None else 1e308), step=0.0)]
        return desc


def declare(node: Node, params: Sequence[Param]) -> dict[str, Any]:
    """Declare ``params`` on ``node`` and return their validated values by name.

    Floating-point parameters accept integers from YAML (``delay_s: 0``); every range
    and choice is checked here, so the error names the parameter and what is allowed.
    A parameter declared already (a managed node configured again after a cleanup) is
    read and checked again, not declared twice.

    Raises
    ------
    ConfigError
        A value has the wrong type or lies outside its range.
    """
    values: dict[str, Any] = {}
    for p in params:
        kind = p.value_type()
        desc = p.descriptor()
        if kind is float or p.default is None:
            desc.dynamic_typing = True  # accept YAML integers for floats; unset stays None
        default = p.default
        if node.has_parameter(p.name):
            values[p.name] = _checked(p, kind, node.get_parameter(p.name).value)
            continue
        try:
            value = node.declare_parameter(p.name, default, desc).value
        except (InvalidParameterValueException, InvalidParameterTypeException):
            given = getattr(node, '_parameter_overrides', {}).get(p.name)
            shown = '' if given is None else f' = {given.value!r}'
            raise ConfigError(f'parameter {p.name}{shown}: must be {p.allowed()} '
                              f'({p.description})') from None
        values[p.name] = _checked(p, kind, value)
    return values


def _checked(p: Param, kind: type, value: Any) -> Any:
    if value is None:
        return None
    bad = ConfigError(f'parameter {p.name} = {value!r}: must be {p.allowed()} ({p.description})')
    if kind is not float and (type(value) is not kind):
        raise bad
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        value = float(value)
        if value != value:
            raise bad
    if kind in (int, float):
        if (p.low is not None and value < p.low) or (p.high is not None and value > p.high):
            raise bad
    if p.choices is not None and value not in p.choices:
        raise bad
    return value


def describe(params: Sequence[Param]) -> str:
    """Text table of ``params`` for ``--help``."""
    lines = []
    for p in params:
        lines.append(f'  {p.name} (default {p.default!r}; {p.allowed()})\n      {p.description}')
    return '\n'.join(lines)


def model_params(rows: Sequence[tuple[str, Any, str, str, str]]) -> tuple[Param, ...]:
    """Parameters for a model's dataclass fields, declared without a value.

    ``rows`` are ``(dotted name, default, unit, allowed, description)``. A parameter
    the user does not set stays ``None`` and the model's preset value applies; the
    model's own validation checks what is set (its error names the parameter, unit and
    range).
    """
    out = []
    for name, default, unit, allowed, description in rows:
        kind = type(default) if default is not None else float
        if kind not in _TYPES:
            kind = float
        out.append(Param(name, None, f'{description} [{unit}]; {allowed}; preset value '
                         f'{default!r} when unset.', kind=kind))
    return tuple(out)


def set_values(values: dict[str, Any], names: Sequence[str]) -> dict[str, Any]:
    """The entries of ``values`` among ``names`` that the user set (not ``None``)."""
    return {n: values[n] for n in names if values.get(n) is not None}
