# SPDX-License-Identifier: Apache-2.0
"""Compensator changes while running: a new gain from the next estimate, a new type that
takes over the samples, the measured delay and the last estimate of the old one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcev_observer.compensators import Compensator, CompensatorConfig

DT_S = 0.01
DT_NS = 10_000_000
DELAY_NS = 400_000_000
N_STEPS = 600
SWITCH = 300


def _cfg(**kw) -> CompensatorConfig:
    return CompensatorConfig.from_dict(kw)


def _signal(k: int) -> float:
    """A smooth signal (a speed-like ramp with a slow wave) [signal unit]."""
    t = k * DT_S
    return 2.0 * t + 3.0 * math.sin(0.8 * t)


def _run(comp: Compensator, change=None, steps: int = N_STEPS) -> np.ndarray:
    """Estimates for t_{k+1} made at step k, samples delayed by DELAY_NS; ``change(comp)``
    runs before step SWITCH and may return the compensator that takes over."""
    out = np.empty(steps)
    sent = 0
    for k in range(steps):
        if change is not None and k == SWITCH:
            comp = change(comp) or comp
        now = k * DT_NS
        while sent * DT_NS + DELAY_NS <= now:  # samples that arrived by t_k
            comp.receive(_signal(sent), sent * DT_NS, sent * DT_NS + DELAY_NS)
            sent += 1
        out[k] = comp.estimate(now + DT_NS)
    return out


def test_setting_the_same_gain_changes_no_estimate():
    config = _cfg(type='sliding', **{'lambda': 0.5})
    plain = _run(Compensator(config, DT_S))
    touched = _run(Compensator(config, DT_S), lambda c: c.set_gain(0.5))
    assert np.array_equal(plain, touched)


def test_a_new_gain_acts_from_the_next_estimate_and_is_reported():
    config = _cfg(type='sliding', **{'lambda': 0.5})
    reported = []

    def change(comp):
        comp.set_gain(2.0)
        reported.append(comp.status()['gain'])

    plain = _run(Compensator(config, DT_S))
    changed = _run(Compensator(config, DT_S), change)
    assert reported == [2.0]
    assert np.array_equal(changed[:SWITCH], plain[:SWITCH])
    assert changed[SWITCH] != plain[SWITCH]
    # the faster observer tracks the ramp-and-wave better once its transient is over
    late = slice(SWITCH + 200, None)
    truth = np.array([_signal(k + 1) for k in range(N_STEPS)])[late]
    assert np.abs(changed[late] - truth).max() < np.abs(plain[late] - truth).max()


def test_an_adaptive_gain_stays_the_delay_product_after_a_new_lambda():
    comp = Compensator(_cfg(type='sliding', adaptive=True), DT_S)
    _run(comp, steps=SWITCH)
    before = comp.gain_per_s
    comp.set_gain(5.0)
    assert comp.gain_per_s == before
    assert math.isclose(before, comp.config.lambda_delay_product / (DELAY_NS * 1e-9), rel_tol=1e-9)


def test_a_new_type_takes_over_samples_delay_counters_and_continues_bit_for_bit():
    """Extrapolation uses only the newest samples: the successor of a zero-order hold
    estimates exactly what an extrapolator that ran from the start estimates."""
    taken = []

    def switch(comp):
        new = comp.switched(_cfg(type='extrapolation', order=1))
        taken.append((comp.status(), new.status()))
        return new

    switched = _run(Compensator(_cfg(type='none'), DT_S), switch)
    reference = _run(Compensator(_cfg(type='extrapolation', order=1), DT_S))
    assert np.array_equal(switched[SWITCH:], reference[SWITCH:])
    old, new = taken[0]
    assert new['compensator'] == 'extrapolation'
    assert new['samples'] == old['samples'] > 0
    assert new['delay'] == pytest.approx(DELAY_NS * 1e-9, abs=1e-12)


@pytest.mark.parametrize(
    ('old', 'new'),
    [
        ('none', 'sliding'),
        ('sliding', 'none'),
        ('none', 'extrapolation'),
        ('sliding', 'extrapolation'),
    ],
    ids=['none-to-sliding', 'sliding-to-none', 'none-to-extrapolation', 'sliding-to-extrapolation'],
)
def test_a_switch_jumps_at_most_the_gap_between_the_two_kinds_never_to_the_initial_value(old, new):
    """The estimate at the switch moves by at most what separates the two compensators
    running side by side (plus a step of the signal), not back to the initial value 0
    (the signal is about 9 there)."""

    def config(kind):
        return _cfg(type=kind, **{'lambda': 0.5})

    est = _run(Compensator(config(old), DT_S), lambda c: c.switched(config(new)))
    ref_old = _run(Compensator(config(old), DT_S))
    ref_new = _run(Compensator(config(new), DT_S))
    signal_step = max(abs(_signal(k + 1) - _signal(k)) for k in range(N_STEPS))
    assert abs(est[SWITCH - 1]) > 5.0
    assert np.array_equal(est[:SWITCH], ref_old[:SWITCH])
    jump = abs(est[SWITCH] - est[SWITCH - 1])
    assert jump <= abs(ref_new[SWITCH] - ref_old[SWITCH]) + 2.0 * signal_step
    assert jump < 0.2 * abs(est[SWITCH - 1])
