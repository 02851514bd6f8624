# SPDX-License-Identifier: Apache-2.0
"""Declare a node's parameters once, with descriptors, read them validated, change them live.

A :class:`Param` is fixed while the node runs (declared ``read_only``, its description
says so) unless it is ``dynamic``. :class:`LiveParameters` takes run-time changes of the
dynamic ones through the node's parameter services (``set_parameters``), in the shape of
ros2/demos' parameter callbacks: the on-set callback validates the whole request (each
value as at start, then the node's own check, e.g. a gain's stability) and refuses it
with ``SetParametersResult(successful=False, reason=...)``; the post-set callback applies
the accepted values, logs each change and publishes it on
:data:`fcev_common.contract.PARAMETER_CHANGES_TOPIC` (relative to the node namespace), so
that the recorder writes it into the bag.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping, Sequence

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterEvent,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from fcev_common import qos
from fcev_common.contract import PARAMETER_CHANGES_TOPIC, relative

__all__ = [
    'ConfigError',
    'LiveParameters',
    'Param',
    'check_change',
    'declare',
    'describe',
    'model_params',
    'with_defaults',
]

_TYPES = (float, int, str, bool)
#: End of the description of a fixed and of a dynamic parameter.
FIXED_NOTE = 'Read-only: fixed while the node runs.'
DYNAMIC_NOTE = 'Dynamic: may be changed while the node runs (set_parameters).'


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
    dynamic : bool
        May be changed while the node runs (:class:`LiveParameters`); False (the
        default) for structure (topics, step period, models): declared read-only.
    kind : type | None
        Type of the parameter (``float``, ``int``, ``str`` or ``bool``) when it is not
        the type of ``default``: for ``default=None`` (the value is ``None`` unless the
        user sets it), or a float parameter whose default is an integer.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple | None = None
    dynamic: bool = False
    kind: type | None = None

    def value_type(self) -> type:
        return self.kind if self.kind is not None else type(self.default)

    def full_description(self) -> str:
        """The description and whether the parameter is fixed or dynamic."""
        return f'{self.description} {DYNAMIC_NOTE if self.dynamic else FIXED_NOTE}'

    def allowed(self) -> str:
        if self.choices is not None:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        if self.low is not None or self.high is not None:
            lo = '-inf' if self.low is None else f'{self.low:g}'
            hi = 'inf' if self.high is None else f'{self.high:g}'
            return f'in [{lo}, {hi}]'
        return f'a {self.value_type().__name__}'

    def descriptor(self) -> ParameterDescriptor:
        desc = ParameterDescriptor(description=self.full_description(), read_only=not self.dynamic)
        if self.choices is not None:
            desc.additional_constraints = 'one of: ' + ', '.join(map(str, self.choices))
        kind = self.value_type()
        if kind is bool:
            return desc
        if kind is int and (self.low is not None or self.high is not None):
            desc.integer_range = [
                IntegerRange(
                    from_value=int(self.low if self.low is not None else -(2**63)),
                    to_value=int(self.high if self.high is not None else 2**63 - 1),
                    step=0,
                )
            ]
        elif kind is float and (self.low is not None or self.high is not None):
            desc.floating_point_range = [
                FloatingPointRange(
                    from_value=float(self.low if self.low is not None else -1e308),
                    to_value=float(self.high if self.high is not None else 1e308),
                    step=0.0,
                )
            ]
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
            raise ConfigError(
                f'parameter {p.name}{shown}: must be {p.allowed()} ({p.description})'
            ) from None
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
        lines.append(
            f'  {p.name} (default {p.default!r}; {p.allowed()}'
            f'{"; dynamic" if p.dynamic else ""})\n      {p.description}'
        )
    return '\n'.join(lines)


def model_params(rows: Sequence[tuple[str, Any, str, str, str]]) -> tuple[Param, ...]:
    """Parameters for a model's dataclass fields (read-only).

    ``rows`` are ``(dotted name, default, unit, allowed, description)``. The node
    declares them with the values of the preset it runs (:func:`with_defaults`), so a
    parameter the user does not set holds the preset's value and a query returns the
    value in force; the model's own validation checks every value (its error names the
    parameter, unit and range).
    """
    out = []
    for name, default, unit, allowed, description in rows:
        kind = type(default) if default is not None else float
        if kind not in _TYPES:
            kind = float
        out.append(
            Param(
                name,
                None,
                f'{description} [{unit}]; {allowed}; default: the '
                f"preset's value ({default!r} in the default preset).",
                kind=kind,
            )
        )
    return tuple(out)


def with_defaults(params: Sequence[Param], values: Mapping[str, Any]) -> tuple[Param, ...]:
    """``params`` with the defaults ``values`` by name (e.g. a model preset's values),
    converted to each parameter's type; parameters not in ``values`` are unchanged."""
    out = []
    for p in params:
        if p.name in values and values[p.name] is not None:
            kind = p.value_type()
            value = values[p.name]
            p = replace(p, default=float(value) if kind is float else value, kind=kind)
        out.append(p)
    return tuple(out)


def check_change(params: Mapping[str, Param], name: str, value: Any) -> Any:
    """The value of a run-time change of parameter ``name``, checked as at start.

    Parameters
    ----------
    params : mapping of str to Param
        The node's parameters by name.
    name : str
        Parameter to change.
    value : object
        Requested value (an integer is taken for a float parameter).

    Returns
    -------
    object
        The checked value (a float for a float parameter).

    Raises
    ------
    ConfigError
        ``name`` is not a parameter of the node, is fixed, or ``value`` has the wrong
        type or lies outside the range; the message names the parameter and what is
        allowed.
    """
    p = params.get(name)
    if p is None:
        raise ConfigError(
            f'parameter {name}: not a parameter of this node that may be changed while it runs'
        )
    if not p.dynamic:
        raise ConfigError(f'parameter {name}: fixed while the node runs (read-only)')
    return _checked(p, p.value_type(), value)


class LiveParameters:
    """Run-time changes of a node's dynamic parameters (see the module documentation).

    Parameters
    ----------
    node : rclpy.node.Node
        The node; create this after the node declared its parameters.
    params : sequence of Param
        The node's parameters; those with ``dynamic`` set may change.
    values : mapping of str to object
        Values in force of the dynamic parameters (as :func:`declare` returned them).
    apply : callable
        ``apply(changes)`` with the checked new values by name; called once per
        accepted request, before the change is published.
    check : callable, optional
        ``check(changes, values)`` with the checked new values and every dynamic value
        after the change; raises :class:`ConfigError` (or ``ValueError``) to refuse
        the request, its message the reason. No side effects.

    Attributes
    ----------
    values : dict
        Values in force of the dynamic parameters.
    """

    def __init__(
        self,
        node: Node,
        params: Sequence[Param],
        values: Mapping[str, Any],
        apply: Callable[[dict[str, Any]], None],
        check: Callable[[dict[str, Any], dict[str, Any]], None] | None = None,
    ) -> None:
        self._node = node
        self._params = {p.name: p for p in params}
        self.values = {p.name: values[p.name] for p in params if p.dynamic}
        self._apply = apply
        self._check = check
        self._pending: dict[str, Any] = {}
        self._publisher = node.create_publisher(
            ParameterEvent, relative(PARAMETER_CHANGES_TOPIC), qos.PARAMETER_CHANGES
        )
        node.add_pre_set_parameters_callback(self._normalise)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_changed)

    def _normalise(self, parameters: list[Parameter]) -> list[Parameter]:
        """Integers given for float parameters become floats (``ros2 param set ... 1``)."""
        out = []
        for item in parameters:
            p = self._params.get(item.name)
            if p is not None and p.value_type() is float and type(item.value) is int:
                item = Parameter(item.name, Parameter.Type.DOUBLE, float(item.value))
            out.append(item)
        return out

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        if not any(self._node.has_parameter(item.name) for item in parameters):
            return SetParametersResult(successful=True)  # a declaration, not a change
        try:
            changes = {
                item.name: check_change(self._params, item.name, item.value) for item in parameters
            }
            if self._check is not None:
                self._check(changes, {**self.values, **changes})
        except (ConfigError, ValueError) as err:
            reason = str(err)
            self._node.get_logger().warning(f'parameter change refused: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        self._pending = changes
        return SetParametersResult(successful=True)

    def _on_changed(self, parameters: list[Parameter]) -> None:
        changes, self._pending = self._pending, {}
        if not changes:
            return
        self._apply(changes)
        now = self._node.get_clock().now()
        for name, value in changes.items():
            self._node.get_logger().info(
                f'parameter {name} = {value!r} (was {self.values[name]!r}) from '
                f't = {now.nanoseconds * 1e-9:.3f} s'
            )
            self.values[name] = value
        event = ParameterEvent(
            node=self._node.get_fully_qualified_name(),
            stamp=now.to_msg(),
            changed_parameters=[item.to_parameter_msg() for item in parameters],
        )
        self._publisher.publish(event)
