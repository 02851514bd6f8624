# SPDX-License-Identifier: Apache-2.0
"""Shared parameter checks: numbers and ranges, choices, keys, dataclass fields, ROS files."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pytest

from fcev_common import errors
from fcev_common.checks import (
    CHECKS,
    Checks,
    allowed_range,
    field_rows,
    flatten,
    kernel_from,
    param,
    param_in,
    parse_allowed,
    text_param,
)


class _PackageError(Exception):
    """Stands for a package's base exception."""


class _PackageParameterError(_PackageError, errors.ParameterError):
    """Stands for a package's ParameterError."""


class _PackageUnknownError(_PackageError, errors.UnknownParameterError):
    """Stands for a package's UnknownParameterError."""


class _PackageFileError(_PackageError, errors.ConfigFileError):
    """Stands for a package's ConfigFileError."""


PACKAGE = Checks(_PackageParameterError, _PackageUnknownError, _PackageFileError, owner='test')


@pytest.mark.parametrize(
    ('value', 'kwargs', 'expected'),
    [
        (3, {}, 3.0),
        (np.float32(0.5), {'low': 0.0, 'high': 1.0}, 0.5),
        (2.0, {'integer': True}, 2),
        (np.int64(7), {'integer': True, 'low': 1}, 7),
        (1.0, {'low': 0.0, 'high': 1.0}, 1.0),
    ],
    ids=['int_to_float', 'numpy_float', 'whole_float_to_int', 'numpy_int', 'closed_bound'],
)
def test_a_number_in_range_is_returned_as_float_or_int(value, kwargs, expected):
    checked = CHECKS.number(value, 'x', '-', **kwargs)
    assert checked == expected and type(checked) is type(expected)


@pytest.mark.parametrize(
    ('value', 'kwargs', 'message'),
    [
        (True, {}, 'x = True: must be a finite number [s]'),
        ('1.5', {'low': 0.0}, "x = '1.5': must be a number in [0, inf) [s]"),
        (math.nan, {'low': 0.0, 'high': 1.0}, 'x = nan: must be a number in [0, 1] [s]'),
        (math.inf, {'low': 0.0, 'low_open': True}, 'x = inf: must be a number in (0, inf) [s]'),
        (
            0.0,
            {'low': 0.0, 'high': 1.0, 'low_open': True},
            'x = 0.0: must be a number in (0, 1] [s]',
        ),
        (
            1.0,
            {'low': 0.0, 'high': 1.0, 'high_open': True},
            'x = 1.0: must be a number in [0, 1) [s]',
        ),
        (
            2.5,
            {'low': 1, 'high': 1000, 'integer': True},
            'x = 2.5: must be an integer in [1, 1000] [s]',
        ),
        (2e6, {'high': 1e6}, 'x = 2000000.0: must be a number in (-inf, 1000000] [s]'),
        (
            -2e300,
            {'low': -1e300, 'high': 1e300},
            'x = -2e+300: must be a number in [-1e+300, 1e+300] [s]',
        ),
    ],
    ids=['bool', 'string', 'nan', 'inf', 'open_low', 'open_high', 'not_whole', 'above', 'huge'],
)
def test_a_bad_number_names_parameter_value_range_and_unit(value, kwargs, message):
    with pytest.raises(errors.ParameterError) as info:
        CHECKS.number(value, 'x', 's', **kwargs)
    assert str(info.value) == message
    assert (info.value.name, info.value.value, info.value.unit) == ('x', value, 's')


def test_checks_raise_the_exception_types_they_are_built_with():
    with pytest.raises(_PackageParameterError):
        PACKAGE.number(-1.0, 'x', '-', 0.0)
    with pytest.raises(_PackageParameterError, match='x = 2: must be true or false'):
        PACKAGE.flag(2, 'x')
    with pytest.raises(
        _PackageUnknownError,
        match=r'n_cell: unknown test parameter in f \(did you '
        r'mean n_cells\?\)',
    ):
        PACKAGE.known(['n_cell'], ['n_cells', 'mass_kg'], 'f')
    assert issubclass(_PackageUnknownError, KeyError)


def test_choice_lists_the_choices_and_keys_suggest_the_closest_key():
    assert CHECKS.choice('sliding', 'kind', ('none', 'sliding')) == 'sliding'
    with pytest.raises(errors.ParameterError, match="kind = 'kalman': must be one of none, slid"):
        CHECKS.choice('kalman', 'kind', ('none', 'sliding'))
    assert CHECKS.keys(None, ('a',), 'x') == {}
    with pytest.raises(errors.ParameterError) as info:
        CHECKS.keys({'delay': 1}, ('delay_s', 'model'), 'link')
    assert str(info.value) == (
        'link.delay = 1: must be one of the keys delay_s, model '
        "(unknown key 'delay'; did you mean delay_s?) [-]"
    )
    with pytest.raises(errors.ParameterError, match='link = 3: must be a mapping with the keys a'):
        CHECKS.keys(3, ('a',), 'link')


@dataclass(frozen=True)
class _Part:
    """A part.

    Attributes
    ----------
    mass_kg : float
        Mass of the part [kg].
    """

    mass_kg: float = param(2.0, 'kg', 0.0, 100.0, low_open=True)
    count: int = param(3, '-', 1, 10, 'how many', integer=True)
    label: str = text_param('a', 'its label')

    def __post_init__(self) -> None:
        CHECKS.fields(self, 'part')


def test_dataclass_fields_are_checked_and_normalised_in_place():
    part = _Part(mass_kg=3, count=4.0)
    assert (part.mass_kg, part.count) == (3.0, 4)
    assert (type(part.mass_kg), type(part.count)) == (float, int)
    with pytest.raises(errors.ParameterError) as info:
        _Part(mass_kg=0)
    assert str(info.value) == 'part.mass_kg = 0: must be a number in (0, 100] [kg]'
    with pytest.raises(errors.ParameterError, match="part.label = ' ': must be a non-empty string"):
        _Part(label=' ')


@CHECKS.parameter_set('motor', ('peak_w', '>=', 'rated_w'), ('idle_w', '<', 'rated_w'))
class _Motor:
    """A motor with limits that depend on each other."""

    rated_w: float = param_in(8.0, 'W', 'a number in (0, 100]')
    peak_w: float = param_in(25.0, 'W', 'a number in (0, 100]')
    idle_w: float = param_in(1.0, 'W', 'a number in [0, 100]')
    n: int = param_in(2, '-', 'an integer in [1, 8]')

    def validate(self) -> None:
        if self.n * self.idle_w > self.rated_w:
            raise errors.ParameterError('motor.idle_w', self.idle_w, 'W', 'a smaller number')

    @property
    def torque_nm(self) -> float:
        return self.peak_w / 10.0


@pytest.mark.parametrize(
    ('kwargs', 'message'),
    [
        (
            {'peak_w': 7.5},
            'motor.peak_w = 7.5: must be a number in [8, 100] (at least motor.rated_w) [W]',
        ),
        (
            {'idle_w': 8.0},
            'motor.idle_w = 8.0: must be a number in [0, 8) (below motor.rated_w) [W]',
        ),
    ],
    ids=['at_least', 'below'],
)
def test_a_limit_set_by_another_field_names_both_and_the_range(kwargs, message):
    assert _Motor(peak_w=8.0, idle_w=3.9).peak_w == 8.0  # the bounds themselves
    with pytest.raises(errors.ParameterError) as info:
        _Motor(**kwargs)
    assert str(info.value) == message


def test_a_parameter_set_is_frozen_checks_its_table_then_its_own_rule():
    motor = _Motor(n=3.0)
    assert (motor.n, type(motor.n)) == (3, int)
    with pytest.raises(dataclasses.FrozenInstanceError):
        motor.n = 4  # type: ignore[misc]
    with pytest.raises(errors.ParameterError, match='motor.n = 9: must be an integer in'):
        _Motor(n=9, idle_w=5.0)  # the table first, then validate()
    with pytest.raises(errors.ParameterError, match='motor.idle_w = 5.0: must be a smaller'):
        _Motor(idle_w=5.0)


@pytest.mark.parametrize(
    ('values', 'kwargs', 'expected'),
    [
        ({'peak_w': 3}, {}, 3.0),
        ({}, {'default': 7.0}, 7.0),
        ({'peak_w': None}, {'default': 7.0}, 7.0),
        ({}, {}, 'motor.peak_w = None: must be a number in (0, 100] (required) [W]'),
        ({'peak_w': 0.0}, {}, 'motor.peak_w = 0.0: must be a number in (0, 100] [W]'),
        (
            {'idle_w': 0.0},
            {'low_open': True},
            'motor.idle_w = 0.0: must be a number in (0, 100] [W]',
        ),
        (
            {'peak_w': '5'},
            {'why': 'or give n'},
            "motor.peak_w = '5': must be a number in (0, 100] (or",
        ),
    ],
    ids=['given', 'absent_default', 'none_default', 'required', 'out_of_range', 'narrowed', 'why'],
)
def test_a_value_read_from_a_mapping_is_checked_against_its_declared_field(
    values, kwargs, expected
):
    key = next(iter(values), 'peak_w')
    if isinstance(expected, float):
        assert CHECKS.declared(_Motor, values, key, 'motor', **kwargs) == expected
        return
    with pytest.raises(errors.ParameterError) as info:
        CHECKS.declared(_Motor, values, key, 'motor', **kwargs)
    assert str(info.value).startswith(expected)


def test_a_range_in_words_is_the_range_of_the_message():
    for allowed in ('a number in (0, 1000000]', 'an integer in [1, 1000]', 'a number in [0, inf)'):
        assert allowed_range(**parse_allowed(allowed)) == allowed
    assert parse_allowed('a number in [-1e5, 0)') == {
        'low': -1e5,
        'high': 0.0,
        'low_open': False,
        'high_open': True,
        'integer': False,
    }
    with pytest.raises(ValueError, match='expected e.g.'):
        parse_allowed('between 0 and 1')


class _MotorKernel(NamedTuple):
    peak_w: float
    torque_nm: float
    n: float
    m_rated_w: float
    loss_w: float


def test_a_kernel_takes_fields_by_name_prefix_or_keyword_all_as_floats():
    motor = _Motor()
    k = kernel_from(_MotorKernel, motor, ('m_', motor), loss_w=1)
    assert k == _MotorKernel(25.0, 2.5, 2.0, 8.0, 1.0)
    assert all(type(v) is float for v in k)
    with pytest.raises(TypeError, match='_MotorKernel.loss_w: no parameter of that name'):
        kernel_from(_MotorKernel, motor, ('m_', motor))
    with pytest.raises(TypeError, match="_MotorKernel has no field 'lost_w'"):
        kernel_from(_MotorKernel, motor, ('m_', motor), loss_w=1.0, lost_w=1.0)


def test_field_rows_take_the_description_from_the_field_or_the_class_docstring():
    assert field_rows(_Part, 'part') == [
        ('part.mass_kg', 2.0, 'kg', 'a number in (0, 100]', 'Mass of the part [kg].'),
        ('part.count', 3, '-', 'an integer in [1, 10]', 'how many'),
        ('part.label', 'a', '-', 'non-empty string', 'its label'),
    ]


def test_allowed_range_opens_infinite_bounds():
    assert allowed_range(0.0, math.inf) == 'a number in [0, inf)'
    assert allowed_range(integer=True) == 'a finite integer'
    assert allowed_range(0.5, 1.0, high_open=True) == 'a number in [0.5, 1)'


def test_parameter_files_merge_wildcard_node_and_slash_node_sections_in_order(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text(
        '/**:\n  ros__parameters:\n    use_sim_time: true\n    a: 1\n    b: 1\n'
        'node:\n  ros__parameters:\n    b: 2\n    c: {d: 2}\n'
        '/node:\n  ros__parameters:\n    c.d: 3\n'
        'other:\n  ros__parameters:\n    a: 9\n'
    )
    assert PACKAGE.parameter_file(path, 'node', ['a', 'b', 'c.d']) == {'a': 1, 'b': 2, 'c.d': 3}
    with pytest.raises(_PackageUnknownError, match=f'c.d: unknown test parameter in {path}'):
        PACKAGE.parameter_file(path, 'node', ['a', 'b'])
    assert PACKAGE.values({'c': {'d': 4}, 'use_sim_time': False}, ['c.d']) == {'c.d': 4}
    assert flatten({'x': {'y': {'z': 1}}, 'w': 2}) == {'x.y.z': 1, 'w': 2}


@pytest.mark.parametrize(
    ('text', 'message'),
    [
        (None, 'cannot read test parameter file'),
        ('node: [1, 2\n', 'p.yaml:2: not valid YAML'),
        ('- 1\n', "expected a mapping 'node: {ros__parameters: ...}'"),
        ('other:\n  ros__parameters: {}\n', "no 'node' section"),
        ('node: {a: 1}\n', "section 'node' has no 'ros__parameters' mapping"),
    ],
    ids=['missing', 'syntax', 'not_mapping', 'no_section', 'no_ros_parameters'],
)
def test_a_bad_parameter_file_is_named_with_what_is_wrong(tmp_path, text, message):
    path = tmp_path / 'p.yaml'
    if text is not None:
        path.write_text(text)
    with pytest.raises(_PackageFileError, match=message) as info:
        PACKAGE.parameter_file(path, 'node')
    assert str(path) in str(info.value)
