# SPDX-License-Identifier: Apache-2.0
"""The per-step kernels the engine's loop calls compile without reference counting.

Every call of a compiled function that takes arrays and runs with the numba runtime
increments and decrements each array's reference count; in the offline engine's loop
(several such calls per step) that was 65-75 % of the loop's time. The per-step kernels
therefore compile with ``_nrt=False`` (docs/performance.md, "Offline engine"). This test
compiles the engine's loop afresh (the cached build cannot be inspected), reads the LLVM IR
of every function it links, and requires each per-step kernel to be there and to contain
no call of ``NRT_incref`` or ``NRT_decref``: a kernel that loses ``_nrt=False`` (or starts
allocating, which makes it need the runtime) fails here instead of silently costing a
factor of three in ``bench/offline.py``.
"""

from __future__ import annotations

import re

import numba
import pytest

from fcev_bringup.engine import engine_loop, simulate
from fcev_bringup.experiment import parse_experiment

#: Kernels the loop calls at every step, as ``module.function``.
PER_STEP_KERNELS = (
    'site.site1_step',
    'site.site1_rig_step',
    'site.site1_battery_rig_step',
    'site.site2_step',
    'site.site2_rig_step',
    'site.site2_road_load_step',
    'motor.motor_rig_core',
    'road_load.road_load_rig_core',
    'model.rig_core',
    'battery.battery_rig_core',
    'compensator_kernels.compensator_receive',
    'compensator_kernels.compensator_estimate',
)

_DEFINE = re.compile(r'^define [^@]*@"?([^"( ]+)', re.MULTILINE)
_NAME_PART = re.compile(r'(\d+)')


def _qualified_name(symbol: str) -> str:
    """``module.function`` of a numba symbol (``_ZN<n>name<n>name...B<n>v<n>...``)."""
    if not symbol.startswith('_ZN'):
        return symbol
    parts, i = [], 3
    while i < len(symbol) and symbol[i].isdigit():
        n = _NAME_PART.match(symbol, i).group(1)
        i += len(n)
        parts.append(symbol[i : i + int(n)])
        i += int(n)
    return '.'.join(parts[-2:])


@pytest.fixture(scope='module')
def refcount_calls():
    """``module.function`` -> number of NRT_incref/NRT_decref calls in its body."""
    exp = parse_experiment(
        {
            'cycle': {'name': 'wltc_class3b', 'end_s': 2.0},
            'step_s': 0.01,
            'recording_period_s': 0.01,
            'link': {'delay_s': [0.4]},
            'compensation': [
                {'compensator': 'sliding', 'lambda': 0.5},
                {'compensator': 'model_based'},
            ],
        }
    )
    simulate(exp)  # types the loop's arguments
    fresh = numba.njit(engine_loop.py_func)
    [signature] = engine_loop.signatures[:1]
    fresh.compile(signature)
    ir = fresh.inspect_llvm(signature)
    calls = {}
    for match, body in zip(_DEFINE.finditer(ir), re.split(r'^define ', ir, flags=re.MULTILINE)[1:]):
        body = body.split('\n}\n', 1)[0]
        name = _qualified_name(match.group(1))
        calls[name] = calls.get(name, 0) + body.count('@NRT_incref') + body.count('@NRT_decref')
    return calls


@pytest.mark.parametrize('kernel', PER_STEP_KERNELS, ids=PER_STEP_KERNELS)
def test_each_per_step_kernel_is_linked_into_the_loop_and_counts_no_references(
    refcount_calls, kernel
):
    assert kernel in refcount_calls, sorted(refcount_calls)
    assert refcount_calls[kernel] == 0, refcount_calls


def test_the_symbol_names_read_as_module_and_function():
    symbol = '_ZN13fcev_observer19compensator_kernels20compensator_estimateB3v46B36c8tJTI'
    assert _qualified_name(symbol) == 'compensator_kernels.compensator_estimate'
