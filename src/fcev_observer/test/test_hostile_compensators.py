# SPDX-License-Identifier: Apache-2.0
"""Hostile input cannot move a compensator (issue 14, "Forged samples", "Huge values",
"Clock trust"; docs/design.md, "Hostile input on the coupling topics").

The findings are shown on :class:`~fcev_observer.compensators.Compensator` (the kernels
both engines run): an attacked compensator is compared with a twin fed only the genuine
samples. The property tests (``hypothesis``) feed any sequence of samples, whatever
their values, stamps and arrivals.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fcev_common.coupling import STAMP_TOLERANCE_NS, coupling_ranges
from fcev_common.diagnostics import WARN, observer_counts, observer_status
from fcev_observer.compensators import Compensator, CompensatorConfig
from fcev_observer.errors import ParameterError
from fcev_observer.stability import FASTEST_PRODUCT, STABLE_PRODUCT_MAX
from fcev_site1.site import Site1Params

MS = 1_000_000
S = 1_000_000_000
DT_S = 0.01
DT = 10 * MS
DELAY = 250 * MS
#: Site 1 receives the power request [W]: its physical range from site 1's parameters.
RANGE = coupling_ranges('site1', Site1Params())['power_request']
KINDS = ('none', 'sliding', 'extrapolation', 'model_based')


def _genuine(k: int) -> float:
    return 30_000.0 * math.sin(0.05 * k)  # a power request [W]


def _compensator(kind: str, ranged: bool = True, **kw) -> Compensator:
    extra = {'order': 2, 'window': 3} if kind == 'extrapolation' else {}
    config = CompensatorConfig.from_dict({'type': kind, **extra, **kw})
    return Compensator(config.with_range(RANGE) if ranged else config, DT_S)


def _step(comp: Compensator, k: int, offset_ns: int = 0, value: float | None = None) -> float:
    """Sample ``k`` (sender clock ``offset_ns`` off) arrives, then the estimate for t_k+1."""
    t = k * DT
    comp.receive(_genuine(k) if value is None else value, t + offset_ns, t + DELAY)
    return comp.estimate(t + DELAY + DT, _genuine(k))


def _twins(kind: str, forged: float, forged_stamp_ns: int, at: int, n: int, ranged=True):
    """A clean compensator and an attacked twin that also receives ``forged`` (stamped
    ``forged_stamp_ns`` after the sample of step ``at``); the attacked one."""
    clean, attacked = _compensator(kind, ranged), _compensator(kind, ranged)
    for k in range(n):
        t = k * DT
        for comp in (clean, attacked):
            comp.receive(_genuine(k), t, t + DELAY)
        if k == at:
            assert not attacked.receive(forged, t + forged_stamp_ns, t + DELAY)
        target = t + DELAY + DT
        est = attacked.estimate(target, _genuine(k))
        assert est == clean.estimate(target, _genuine(k)), k
        assert math.isfinite(est) and RANGE.low <= est <= RANGE.high, k
    return attacked


@pytest.mark.parametrize('ranged', [False, True], ids=['default-range', 'physical-range'])
@pytest.mark.parametrize('kind', KINDS)
def test_a_1e308_sample_does_not_move_the_estimate_out_of_range(kind, ranged):
    """Before: the sliding estimate went to about 1e306, extrapolation to -inf. Now the
    sample is dropped (out of range) and the estimates are those of a clean twin."""
    attacked = _twins(kind, 1e308, DT // 2, at=100, n=300, ranged=ranged)
    assert attacked.status()['out_of_range'] == 1


@pytest.mark.parametrize('kind', ['extrapolation', 'sliding'])
def test_an_estimate_beyond_the_physical_range_is_clamped_to_it(kind):
    comp = _compensator(kind, **{'lambda': 50.0, 'allow_unstable': True})
    for k in range(50):  # a ramp towards the top of the range
        t = k * DT
        comp.receive(RANGE.high * k / 50, t, t + DELAY)
        est = comp.estimate(t + DELAY + DT, 0.0)
        assert RANGE.low <= est <= RANGE.high
    far = comp.estimate(3600 * S, 0.0)  # an hour ahead (for sliding: one Euler step)
    assert RANGE.low <= far <= RANGE.high
    if kind == 'extrapolation':
        assert far == RANGE.high  # on the ramp


def test_a_range_must_not_be_empty():
    with pytest.raises(ParameterError, match=r'compensator\.high'):
        CompensatorConfig.from_dict({'low': 1.0, 'high': 1.0})


@pytest.mark.parametrize('kind', KINDS)
def test_a_sample_stamped_an_hour_ahead_does_not_lock_the_compensator(kind):
    """Before: the forged sample was taken and every later genuine one dropped as late."""
    attacked = _twins(kind, 2000.0, 3600 * S, at=49, n=999)  # then 949 genuine samples
    s = attacked.status()
    assert (s['ahead'], s['late'], s['samples']) == (1, 0, 999)


@pytest.mark.parametrize('kind', ['none', 'sliding', 'model_based'])
def test_a_sender_clock_step_back_re_anchors_the_stream(kind):
    """The sender's clock steps back 2 s: the first sample of the new time line is late,
    the second re-anchors the stream; before, all of them were late for 2 s (200 samples)."""
    comp = _compensator(kind)
    for k in range(100):
        _step(comp, k)
    for k in range(100, 250):
        _step(comp, k, offset_ns=-2 * S)
    s = comp.status()
    assert (s['late'], s['clock_steps'], s['samples']) == (1, 1, 249)
    if kind == 'none':
        assert comp.estimate(251 * DT + DELAY, 0.0) == _genuine(249)
    assert comp.buffers.state[0, 3] == pytest.approx((DELAY + 2 * S) * 1e-9)  # last delay


def test_a_measured_delay_below_zero_does_not_jump_the_adaptive_gain_and_stable_is_honest():
    """The sender's clock runs 0.3 s ahead: samples arrive 50 ms before their stamps.
    Before: the gain jumped to product/dt = 36.8 1/s and ``stable`` read True."""
    comp = _compensator('sliding', adaptive=True)
    for k in range(200):
        _step(comp, k)
    gain = comp.gain_per_s
    assert gain == pytest.approx(FASTEST_PRODUCT / 0.25) and comp.stable
    for k in range(200, 400):
        _step(comp, k, offset_ns=300 * MS)
    assert comp.gain_per_s == gain  # the delay is not measured: the gain stays
    assert comp.delay_s == pytest.approx(0.25)
    assert not comp.stable and comp.status()['stable'] is False


def test_a_first_sample_arriving_before_its_stamp_leaves_the_configured_gain():
    comp = _compensator('sliding', adaptive=True, **{'lambda': 2.0})
    _step(comp, 0, offset_ns=300 * MS)  # arrives 50 ms before its stamp
    assert comp.gain_per_s == 2.0 and math.isnan(comp.delay_s) and not comp.stable


# ------------------------------------------------------------------ properties
_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, RANGE.high, RANGE.low, 0.0]),
)
_samples = st.lists(
    st.tuples(_values, st.integers(-(10**12), 10**13), st.integers(0, 10**13)), max_size=30
)


@settings(max_examples=60, deadline=None)
@given(kind=st.sampled_from(KINDS), adaptive=st.booleans(), samples=_samples)
def test_for_any_samples_the_estimate_stays_finite_and_in_range(kind, adaptive, samples):
    comp = _compensator(kind, adaptive=adaptive and kind == 'sliding')
    for i, (value, stamp, arrival) in enumerate(samples):
        comp.receive(value, stamp, arrival)
        est = comp.estimate((i + 1) * 10**12, 0.0)
        assert math.isfinite(est) and RANGE.low <= est <= RANGE.high
        if kind == 'sliding' and math.isfinite(comp.delay_s) and comp.delay_s > 0.0:
            assert comp.gain_per_s * comp.delay_s < STABLE_PRODUCT_MAX or not adaptive


@settings(max_examples=60, deadline=None)
@given(samples=_samples)
def test_a_genuine_stream_that_resumes_is_followed_within_the_tolerance_plus_one_step(samples):
    """Whatever came before, a genuine stream on a clock past every earlier arrival is
    followed (the hold gives its newest sample) within the stamp tolerance plus one step."""
    comp = _compensator('none')
    for i, (value, stamp, arrival) in enumerate(samples):
        comp.receive(value, stamp, arrival)
        comp.estimate((i + 1) * DT, 0.0)
    t0 = 2 * 10**13
    for i in range(STAMP_TOLERANCE_NS // DT + 2):
        t = t0 + i * DT
        comp.receive(_genuine(i), t, t + DELAY)
        assert comp.estimate(t + DELAY + DT, 0.0) == _genuine(i), i


def test_rejected_samples_raise_warn_on_the_observers_diagnostics():
    comps = [_compensator('sliding'), _compensator('sliding')]
    for k in range(10):
        for comp in comps:
            _step(comp, k)
    assert not comps[0].receive(1e308, 10 * DT, 10 * DT + DELAY)
    assert not comps[1].receive(1.0, 3600 * S, 10 * DT + DELAY)
    counts = observer_counts([c.status() for c in comps], ('speed', 'power'), 0)
    status = observer_status('site1', counts)
    assert (status.level, status.value('rejected')) == (WARN, '1')
