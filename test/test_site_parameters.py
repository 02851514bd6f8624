# SPDX-License-Identifier: Apache-2.0
"""Every declared parameter of both sites refuses a value outside its declared range.

The declaration (unit, range, description) drives the node's parameter descriptions and
the generated parameter files; here each parameter of ``Site1Params`` and ``Site2Params``
gets a value just below and just above the range its declaration states, and a string,
through the sites' loaders. The error must be the site's own ``ParameterError`` and
name the parameter, the value, the declared range and the unit.
"""

from __future__ import annotations

import re

import pytest

from fcev_site1 import errors as errors1
from fcev_site1.site import Site1Params, load_site1_params
from fcev_site2 import errors as errors2
from fcev_site2.params import load_site2_params, parameter_rows

SITES = {
    'site1': (load_site1_params, Site1Params.parameter_rows(), errors1.ParameterError),
    'site2': (load_site2_params, parameter_rows(), errors2.ParameterError),
}
_RANGE = re.compile(r'^an? (number|integer) in ([\[(])(\S+), (\S+)([\])])$')


def _outside(allowed: str) -> list[float]:
    """A value just below and one just above the range ``allowed`` states."""
    match = _RANGE.match(allowed)
    assert match, allowed
    kind, left, low, high, right = match.groups()
    low_v, high_v = float(low), float(high)
    step = 1.0 if kind == 'integer' else 1e-6 * max(1.0, abs(low_v), abs(high_v))
    return [low_v if left == '(' else low_v - step, high_v if right == ')' else high_v + step]


def _cases() -> list[tuple[str, str, str, str, object]]:
    cases = []
    for site, (_, rows, _) in SITES.items():
        for name, _, unit, allowed, _ in rows:
            if allowed == 'non-empty string':
                cases.append((site, name, unit, 'a non-empty string', ''))
                continue
            cases.extend((site, name, unit, allowed, value) for value in (*_outside(allowed), 'x'))
    return cases


CASES = _cases()


@pytest.mark.parametrize(
    ('site', 'name', 'unit', 'allowed', 'value'),
    CASES,
    ids=[f'{c[0]}:{c[1]}={c[4]!r}' for c in CASES],
)
def test_a_value_outside_the_declared_range_is_refused_naming_parameter_range_and_unit(
    site, name, unit, allowed, value
):
    load, _, error = SITES[site]
    with pytest.raises(error) as info:
        load(overrides={name: value})
    assert str(info.value) == f'{name} = {value!r}: must be {allowed} [{unit}]'


@pytest.mark.parametrize('site', SITES)
def test_every_numeric_parameter_is_declared_with_a_range(site):
    _, rows, _ = SITES[site]
    numeric = [row for row in rows if row[3] != 'non-empty string']
    assert len(numeric) >= 20
    assert all(_RANGE.match(row[3]) for row in numeric)
