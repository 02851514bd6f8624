# SPDX-License-Identifier: Apache-2.0
"""Compensator kernels: the numba functions and the buffers they work on.

Every compensator type of :mod:`fcev_observer.compensators` runs through the functions
of this module, ``numba.njit(cache=True)`` functions on a batch of ``B`` rows, so that
they can be called from another njit function (the offline engine's time loop) as well
as from Python (the observer node, through :class:`fcev_observer.compensators.Compensator`,
a batch of one).

Every kernel takes, first,

``p`` : :class:`CompensatorKernel`
    Parameters (floats and ints) of the compensator, from
    :meth:`fcev_observer.compensators.CompensatorConfig.kernel`;
``buf`` : :class:`CompensatorBuffers`
    Arrays of shape ``(B, ...)``: state, counters, sample ring and history ring;
``b`` : int
    The row (run) to work on.

:func:`compensator_receive` hands one received sample to row ``b``,
:func:`compensator_estimate` makes the estimate for a target time; :func:`feed_arrived`
and :func:`estimate_on_grid` drive both over a sender grid (the reference loop of one
link direction).

Notes
-----
Discretisation of the sliding observer (explicit Euler from the previous target
``t_{k-1}`` to the new target ``t_k``, ``h = t_k - t_{k-1}``), with ``s`` the newest
received sample (stamp ``t_s``, value ``x_s``) and ``s'`` the one before::

    x_hat_k = x_hat_{k-1} + (x_s - x_u) - h*lambda*(x_hat(t_s) - x_s)

where ``x_u`` is the newest sample at the previous estimate (``x_u = x_s`` when nothing
new came in; no feed-forward before the first sample). The feed-forward term is the
exact integral of ``xdot_d(t - t_d)`` over the step: the change of the delayed signal.
With one sample per step (constant delay, no loss) it equals ``h*xdot_s`` with ``xdot_s
= (x_s - x_s')/(t_s - t_s')``; when arrivals are irregular (jitter, a real network, a
late wake-up: no sample in one step, two in the next), the slope form would count a
sample interval twice or not at all and the error would decay only with ``lambda``.

``x_hat(t_s)`` is read (linear interpolation) from the observer's own estimate
history at the sample's stamp; before the first estimate it is ``initial_value``.
The delay ``t_d`` is implicit: the age of the newest sample. Adaptive gain:
``lambda = lambda_delay_product / max(t_d_meas, dt)`` with ``t_d_meas`` the measured
delay ``arrival - stamp`` smoothed by a first-order filter of time constant
``delay_filter_s`` (per sample: ``alpha = 1 - exp(-(t_s - t_s')/delay_filter_s)``).

Hostile input (docs/design.md, "Hostile input on the coupling topics"): a sample outside
``[low, high]`` or stamped more than ``stamp_tolerance_s`` ahead of its arrival is
dropped and counted; :data:`REANCHOR_SAMPLES` samples in a row, each stamped more than
``stamp_tolerance_s`` behind the newest accepted one and newer than the one before, are a
sender clock step back: the samples of the old time line are forgotten and the stream is
followed on the new stamps. A delay ``arrival - stamp < 0`` (the sender's clock ahead) is
not measured: the smoothed delay and the adaptive gain stay, so ``lambda * t_d_meas <=
lambda_delay_product`` always. Every estimate is clamped to ``[low, high]``.

Model-based: the residual ``r = x_s - x_model(t_s)`` (model history at the stamp) is
held (``filter_s = 0``) or low-pass filtered with time constant ``filter_s``; the
estimate is ``x_model(t_k) + r_f``.

Model-aligned: the same residual, but the estimate for ``t_k`` is the copy's output of
the previous estimate, ``x_model(t_{k-1}) + r_f`` (``model_now`` before the copy has a
history). ``x_model(t_k)`` is the remote site's output *of* step ``k``, while an ideal
link delivers at step ``k`` the remote output of step ``k-1`` (the exchange lag of the
directly coupled loop, ``fcev_bringup.engine``): ``model_based`` leads that by one step,
``model_aligned`` delivers exactly what the ideal link does when the copy is exact
(``docs/compensation.md``).

Extrapolation: least-squares polynomial of order ``q = min(order, m - 1)`` through the
newest ``m = min(window, samples)`` samples, in the time ``tau = (t - t_s) / T`` scaled
by the span ``T`` of the samples, solved by Gaussian elimination with partial pivoting
(normal equations) and evaluated at the target time.

Speed: the kernels that run once per step and signal (:func:`compensator_receive`,
:func:`compensator_estimate` and their helpers) allocate nothing and return no array, so
they are compiled without the numba runtime's reference counting (``_nrt=False``). With
it, every call increfs and decrefs each array of the ``CompensatorBuffers`` tuple (seven
atomic operations each way, a tuple of arrays is not pruned), which was most of the time
of an offline run with observers (docs/performance.md, "Offline engine"). The history
ring is searched without ``%`` (the ring index wraps by one subtraction). Results are bit
for bit those of the reference-counted kernels.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from .errors import ParameterError

__all__ = [
    'COUNTER_NAMES',
    'CT_AHEAD',
    'CT_CLOCK_STEPS',
    'CT_INVALID',
    'CT_LATE',
    'CT_OUT_OF_RANGE',
    'CT_SAMPLES',
    'CompensatorBuffers',
    'CompensatorKernel',
    'KIND_EXTRAPOLATION',
    'KIND_MODEL_ALIGNED',
    'KIND_MODEL_BASED',
    'KIND_NONE',
    'KIND_SLIDING',
    'N_COUNTERS',
    'N_SCRATCH',
    'N_STATE',
    'REANCHOR_SAMPLES',
    'STATE_NAMES',
    'ST_DELAY_S',
    'ST_ESTIMATE',
    'ST_LAMBDA',
    'ST_RESIDUAL',
    'allocate_buffers',
    'compensator_estimate',
    'compensator_receive',
    'compensator_reset',
    'estimate_on_grid',
    'feed_arrived',
    'init_buffers',
]

# kinds: the position of the type's name in the tuple of compensator types
KIND_NONE = 0
KIND_SLIDING = 1
KIND_EXTRAPOLATION = 2
KIND_MODEL_BASED = 3
KIND_MODEL_ALIGNED = 4

# float state columns
ST_ESTIMATE = 0  # last estimate [signal unit]
ST_LAMBDA = 1  # gain in use [1/s] (engine may set it per row before the run)
ST_DELAY_S = 2  # smoothed measured delay arrival - stamp [s]
ST_LAST_DELAY_S = 3  # last measured delay [s]
ST_RESIDUAL = 4  # filtered model residual [signal unit]
ST_USED_VALUE = 5  # sliding: value of the newest sample at the previous estimate
N_STATE = 6
STATE_NAMES = ('estimate', 'lambda', 'delay', 'last_delay', 'residual', 'used_value')

# int64 counter columns
CT_SAMPLES = 0  # accepted samples
CT_RING_COUNT = 1
CT_RING_HEAD = 2
CT_HIST_COUNT = 3
CT_HIST_HEAD = 4
CT_LAST_TARGET_NS = 5
CT_LATE = 6  # dropped: stamp not newer than the newest accepted one
CT_INVALID = 7  # dropped: NaN/inf value
CT_USED_STAMP_NS = 8  # stamp of the newest sample at the previous estimate (sliding,
# model_based: the sample last used for the residual)
CT_STARTED = 9  # estimate called at least once
CT_HIST_MISSES = 10  # lookups older than the history kept
CT_OUT_OF_RANGE = 11  # dropped: value outside [low, high]
CT_AHEAD = 12  # dropped: stamp more than stamp_tolerance_s ahead of the arrival
CT_CLOCK_STEPS = 13  # re-anchored on a sender clock step back
CT_BEHIND = 14  # far-behind samples in a row, each newer than the one before
CT_BEHIND_STAMP_NS = 15  # stamp of the last far-behind sample
N_COUNTERS = 16
COUNTER_NAMES = (
    'samples',
    'ring_count',
    'ring_head',
    'hist_count',
    'hist_head',
    'last_target_ns',
    'late',
    'invalid',
    'used_stamp_ns',
    'started',
    'history_misses',
    'out_of_range',
    'ahead',
    'clock_steps',
    'behind',
    'behind_stamp_ns',
)
N_SCRATCH = 32
#: Far-behind samples in a row that re-anchor the stream on a sender clock step back.
REANCHOR_SAMPLES = 2
_NO_STAMP = np.iinfo(np.int64).min


class CompensatorKernel(NamedTuple):
    """Kernel parameters (floats/ints) of one compensator, see :class:`CompensatorConfig`."""

    kind: int
    lambda_per_s: float
    adaptive: int
    lambda_delay_product: float
    order: int
    window: int
    filter_s: float
    delay_filter_s: float
    initial_value: float
    dt_s: float
    ring_size: int
    history_size: int
    low: float
    high: float
    stamp_tolerance_s: float


class CompensatorBuffers(NamedTuple):
    """State of a batch of compensators (row ``b`` = one run).

    Attributes
    ----------
    state : numpy.ndarray
        ``(B, N_STATE)`` float64, columns ``ST_*``.
    counters : numpy.ndarray
        ``(B, N_COUNTERS)`` int64, columns ``CT_*``.
    sample_ns, sample_value : numpy.ndarray
        Ring buffer of the last received samples, ``(B, ring_size)`` int64 / float64.
    history_ns, history_value : numpy.ndarray
        Ring buffer of the estimate history (``sliding``) or of the model-copy history
        (``model_based``), ``(B, history_size)`` int64 / float64.
    scratch : numpy.ndarray
        ``(B, 32)`` float64 work space (least-squares system).
    """

    state: np.ndarray
    counters: np.ndarray
    sample_ns: np.ndarray
    sample_value: np.ndarray
    history_ns: np.ndarray
    history_value: np.ndarray
    scratch: np.ndarray


# ------------------------------------------------------------------------ kernels
@numba.njit(cache=True)
def compensator_reset(p, buf, b):
    """Reset row ``b`` to the initial state (gain from the parameters)."""
    for i in range(buf.state.shape[1]):
        buf.state[b, i] = 0.0
    for i in range(buf.counters.shape[1]):
        buf.counters[b, i] = 0
    buf.state[b, ST_ESTIMATE] = p.initial_value
    buf.state[b, ST_LAMBDA] = p.lambda_per_s
    buf.state[b, ST_DELAY_S] = np.nan
    buf.state[b, ST_LAST_DELAY_S] = np.nan
    buf.counters[b, CT_RING_HEAD] = -1
    buf.counters[b, CT_HIST_HEAD] = -1
    buf.counters[b, CT_USED_STAMP_NS] = _NO_STAMP


@numba.njit(cache=True)
def init_buffers(p, buf):
    """Reset every row of ``buf``."""
    for b in range(buf.state.shape[0]):
        compensator_reset(p, buf, b)


@numba.njit(cache=True, _nrt=False)
def compensator_receive(p, buf, b, value, stamp_ns, arrival_ns):
    """Hand one received sample to row ``b`` (``p``, ``buf``, ``b``: see the module notes).

    Parameters
    ----------
    value : float
        Sample value x_d(t_s) [signal unit].
    stamp_ns : int
        Sample time t_s (sender stamp) [ns].
    arrival_ns : int
        Arrival time [ns] (for the delay measurement).

    Returns
    -------
    int
        1 accepted, 0 dropped as late (stamp not newer than the newest accepted),
        -1 dropped as invalid (NaN/inf), -2 dropped as out of range, -3 dropped as
        stamped more than ``stamp_tolerance_s`` ahead of its arrival.
    """
    if not np.isfinite(value):
        buf.counters[b, CT_INVALID] += 1
        return -1
    if value < p.low or value > p.high:
        buf.counters[b, CT_OUT_OF_RANGE] += 1
        return -2
    if (stamp_ns - arrival_ns) * 1e-9 > p.stamp_tolerance_s:
        buf.counters[b, CT_AHEAD] += 1
        return -3
    count = buf.counters[b, CT_RING_COUNT]
    head = buf.counters[b, CT_RING_HEAD]
    if count > 0 and stamp_ns <= buf.sample_ns[b, head]:
        if (buf.sample_ns[b, head] - stamp_ns) * 1e-9 <= p.stamp_tolerance_s:
            buf.counters[b, CT_BEHIND] = 0
            buf.counters[b, CT_LATE] += 1
            return 0
        # far behind: a sender clock step back once REANCHOR_SAMPLES come in a row
        if buf.counters[b, CT_BEHIND] > 0 and stamp_ns > buf.counters[b, CT_BEHIND_STAMP_NS]:
            buf.counters[b, CT_BEHIND] += 1
        else:
            buf.counters[b, CT_BEHIND] = 1
        buf.counters[b, CT_BEHIND_STAMP_NS] = stamp_ns
        if buf.counters[b, CT_BEHIND] < REANCHOR_SAMPLES:
            buf.counters[b, CT_LATE] += 1
            return 0
        # re-anchor on the new stamps: forget the samples of the old time line
        buf.counters[b, CT_CLOCK_STEPS] += 1
        count = 0
        buf.counters[b, CT_RING_COUNT] = 0
        if buf.counters[b, CT_USED_STAMP_NS] != _NO_STAMP:
            buf.counters[b, CT_USED_STAMP_NS] = stamp_ns - 1
    buf.counters[b, CT_BEHIND] = 0
    delay_s = (arrival_ns - stamp_ns) * 1e-9
    buf.state[b, ST_LAST_DELAY_S] = delay_s
    if delay_s < 0.0:
        pass  # arrived before it was sent: the clocks disagree, no delay measured
    elif count == 0 or not np.isfinite(buf.state[b, ST_DELAY_S]):
        buf.state[b, ST_DELAY_S] = delay_s
    else:
        if p.delay_filter_s > 0.0:
            alpha = 1.0 - math.exp(-(stamp_ns - buf.sample_ns[b, head]) * 1e-9 / p.delay_filter_s)
        else:
            alpha = 1.0
        buf.state[b, ST_DELAY_S] += alpha * (delay_s - buf.state[b, ST_DELAY_S])
    if p.adaptive != 0 and np.isfinite(buf.state[b, ST_DELAY_S]):
        td = buf.state[b, ST_DELAY_S]
        if td < p.dt_s:
            td = p.dt_s
        buf.state[b, ST_LAMBDA] = p.lambda_delay_product / td
    size = buf.sample_ns.shape[1]
    head = (head + 1) % size
    buf.sample_ns[b, head] = stamp_ns
    buf.sample_value[b, head] = value
    buf.counters[b, CT_RING_HEAD] = head
    if count < size:
        buf.counters[b, CT_RING_COUNT] = count + 1
    buf.counters[b, CT_SAMPLES] += 1
    return 1


@numba.njit(cache=True, _nrt=False)
def _history_push(buf, b, t_ns, value):
    size = buf.history_ns.shape[1]
    head = (buf.counters[b, CT_HIST_HEAD] + 1) % size
    buf.history_ns[b, head] = t_ns
    buf.history_value[b, head] = value
    buf.counters[b, CT_HIST_HEAD] = head
    if buf.counters[b, CT_HIST_COUNT] < size:
        buf.counters[b, CT_HIST_COUNT] += 1


@numba.njit(cache=True, _nrt=False)
def _history_at(buf, b, t_ns, before_value):
    """History value at ``t_ns`` (linear interpolation); ``before_value`` before it starts."""
    count = buf.counters[b, CT_HIST_COUNT]
    if count == 0:
        return before_value
    size = buf.history_ns.shape[1]
    head = buf.counters[b, CT_HIST_HEAD]
    first = (head - count + 1) % size
    if t_ns >= buf.history_ns[b, head]:
        return buf.history_value[b, head]
    if t_ns < buf.history_ns[b, first]:
        if count == size:
            buf.counters[b, CT_HIST_MISSES] += 1
            return buf.history_value[b, first]
        return before_value
    lo = 0  # history_ns[first + lo] <= t_ns
    hi = count - 1  # history_ns[first + hi] > t_ns
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        i = first + mid
        if i >= size:
            i -= size
        if buf.history_ns[b, i] <= t_ns:
            lo = mid
        else:
            hi = mid
    i0 = first + lo
    if i0 >= size:
        i0 -= size
    i1 = first + hi
    if i1 >= size:
        i1 -= size
    t0 = buf.history_ns[b, i0]
    t1 = buf.history_ns[b, i1]
    v0 = buf.history_value[b, i0]
    if t1 == t0:
        return v0
    w = (t_ns - t0) / (t1 - t0)
    return v0 + w * (buf.history_value[b, i1] - v0)


@numba.njit(cache=True, _nrt=False)
def _extrapolate(p, buf, b, target_ns):
    count = buf.counters[b, CT_RING_COUNT]
    if count == 0:
        return p.initial_value
    size = buf.sample_ns.shape[1]
    head = buf.counters[b, CT_RING_HEAD]
    m = p.window if p.window < count else count
    q = p.order if p.order < m - 1 else m - 1
    t_ref = buf.sample_ns[b, head]
    oldest = buf.sample_ns[b, (head - m + 1) % size]
    scale = (t_ref - oldest) * 1e-9
    if scale <= 0.0:
        scale = 1.0
    n = q + 1
    s = buf.scratch
    for i in range(n * n + n):
        s[b, i] = 0.0
    for i in range(m):
        idx = (head - i) % size
        tau = (buf.sample_ns[b, idx] - t_ref) * 1e-9 / scale
        x = buf.sample_value[b, idx]
        for r in range(n):
            pr = tau**r
            s[b, n * n + r] += pr * x
            for c in range(n):
                s[b, r * n + c] += pr * tau**c
    # Gaussian elimination with partial pivoting on [A | rhs] stored in scratch
    for col in range(n):
        piv = col
        best = abs(s[b, col * n + col])
        for r in range(col + 1, n):
            if abs(s[b, r * n + col]) > best:
                best = abs(s[b, r * n + col])
                piv = r
        if piv != col:
            for c in range(n):
                tmp = s[b, col * n + c]
                s[b, col * n + c] = s[b, piv * n + c]
                s[b, piv * n + c] = tmp
            tmp = s[b, n * n + col]
            s[b, n * n + col] = s[b, n * n + piv]
            s[b, n * n + piv] = tmp
        d = s[b, col * n + col]
        for r in range(col + 1, n):
            f = s[b, r * n + col] / d
            for c in range(col, n):
                s[b, r * n + c] -= f * s[b, col * n + c]
            s[b, n * n + r] -= f * s[b, n * n + col]
    base = n * n + n
    for r in range(n - 1, -1, -1):
        acc = s[b, n * n + r]
        for c in range(r + 1, n):
            acc -= s[b, r * n + c] * s[b, base + c]
        s[b, base + r] = acc / s[b, r * n + r]
    tau_t = (target_ns - t_ref) * 1e-9 / scale
    y = 0.0
    for r in range(n - 1, -1, -1):
        y = y * tau_t + s[b, base + r]
    return y


@numba.njit(cache=True, _nrt=False)
def _in_range(p, y, fallback):
    """``y`` clamped to ``[low, high]``; ``fallback`` (clamped) if ``y`` is NaN."""
    if y != y:
        y = fallback
    if y < p.low:
        return p.low
    if y > p.high:
        return p.high
    return y


@numba.njit(cache=True, _nrt=False)
def compensator_estimate(p, buf, b, target_ns, model_now):
    """Estimate of the remote signal FOR ``target_ns`` from the samples received so far.

    Call once per receiver step (at step ``k-1`` with ``target_ns = t_k``), after the
    samples that arrived by ``t_{k-1}`` were given to :func:`compensator_receive`
    (``p``, ``buf``, ``b``: see the module notes).

    Parameters
    ----------
    target_ns : int
        Time the estimate is for [ns].
    model_now : float
        Local model copy's output at ``target_ns`` (``model_based`` only; ignored by
        the other types, pass ``nan``).

    Returns
    -------
    float
        Estimate [signal unit] (also stored in ``state[b, ST_ESTIMATE]``), clamped to
        ``[low, high]`` (a NaN keeps the last estimate).
    """
    started = buf.counters[b, CT_STARTED] != 0
    last_target = buf.counters[b, CT_LAST_TARGET_NS]
    if started and target_ns <= last_target:
        # clock did not advance: nothing to integrate, keep the last estimate
        if p.kind == KIND_MODEL_BASED:
            return _in_range(p, model_now + buf.state[b, ST_RESIDUAL], buf.state[b, ST_ESTIMATE])
        return buf.state[b, ST_ESTIMATE]
    h = (target_ns - last_target) * 1e-9 if started else p.dt_s
    count = buf.counters[b, CT_RING_COUNT]
    head = buf.counters[b, CT_RING_HEAD]
    kind = p.kind
    if kind == KIND_NONE:
        y = buf.sample_value[b, head] if count > 0 else p.initial_value
    elif kind == KIND_SLIDING:
        x_prev = buf.state[b, ST_ESTIMATE]
        if count > 0:
            t_s = buf.sample_ns[b, head]
            x_s = buf.sample_value[b, head]
            increment = 0.0
            if buf.counters[b, CT_USED_STAMP_NS] != _NO_STAMP:
                increment = x_s - buf.state[b, ST_USED_VALUE]
            buf.counters[b, CT_USED_STAMP_NS] = t_s
            buf.state[b, ST_USED_VALUE] = x_s
            x_hat_s = _history_at(buf, b, t_s, p.initial_value)
            y = x_prev + increment - h * buf.state[b, ST_LAMBDA] * (x_hat_s - x_s)
        else:
            y = x_prev
        y = _in_range(p, y, x_prev)
        _history_push(buf, b, target_ns, y)
    elif kind == KIND_EXTRAPOLATION:
        y = _extrapolate(p, buf, b, target_ns)
    else:
        # model_aligned: the copy's output of the previous step (the value an ideal link
        # delivers), model_now before the copy has a history
        before = model_now
        if buf.counters[b, CT_HIST_COUNT] > 0:
            before = buf.history_value[b, buf.counters[b, CT_HIST_HEAD]]
        _history_push(buf, b, target_ns, model_now)
        if count > 0:
            t_s = buf.sample_ns[b, head]
            used = buf.counters[b, CT_USED_STAMP_NS]
            hsize = buf.history_ns.shape[1]
            kept = buf.counters[b, CT_HIST_COUNT]
            oldest = (buf.counters[b, CT_HIST_HEAD] - kept + 1) % hsize
            if kind == KIND_MODEL_ALIGNED and kept < hsize and t_s < buf.history_ns[b, oldest]:
                # model_aligned: a sample from before the copy's first output has no copy
                # value to be compared with (model_based takes that first output)
                used = t_s
            if t_s > used:
                x_model_s = _history_at(buf, b, t_s, buf.history_value[b, oldest])
                r = buf.sample_value[b, head] - x_model_s
                if p.filter_s > 0.0 and used != _NO_STAMP:
                    alpha = 1.0 - math.exp(-(t_s - used) * 1e-9 / p.filter_s)
                else:
                    alpha = 1.0
                buf.state[b, ST_RESIDUAL] += alpha * (r - buf.state[b, ST_RESIDUAL])
                buf.counters[b, CT_USED_STAMP_NS] = t_s
        if kind == KIND_MODEL_ALIGNED:
            y = before + buf.state[b, ST_RESIDUAL]
        else:
            y = model_now + buf.state[b, ST_RESIDUAL]
    y = _in_range(p, y, buf.state[b, ST_ESTIMATE])
    buf.state[b, ST_ESTIMATE] = y
    buf.counters[b, CT_LAST_TARGET_NS] = target_ns
    buf.counters[b, CT_STARTED] = 1
    return y


@numba.njit(cache=True)
def feed_arrived(p, buf, b, values, arrival_ns, order, ptr, threshold_ns, t0_ns, dt_ns):
    """Give row ``b`` every sample that arrived by ``threshold_ns`` (grid face helper).

    Parameters
    ----------
    values : numpy.ndarray
        Sender samples ``x_d(t_j)``, ``t_j = t0_ns + j*dt_ns`` (only entries already
        computed are read: an arrived sample has ``j*dt <= arrival - t0``).
    arrival_ns : numpy.ndarray
        int64 arrivals from ``Channel.schedule`` (``LOST_NS`` for lost).
    order : numpy.ndarray
        ``link.delivery_order(arrival_ns)``.
    ptr : int
        Position in ``order`` of the next sample not yet fed.
    threshold_ns : int
        Feed samples with ``arrival <= threshold_ns`` (``t_{k-1}`` for step ``k``).

    Returns
    -------
    int
        New ``ptr``.
    """
    n = order.size
    while ptr < n:
        j = order[ptr]
        a = arrival_ns[j]
        if a > threshold_ns:
            break
        compensator_receive(p, buf, b, values[j], t0_ns + j * dt_ns, a)
        ptr += 1
    return ptr


@numba.njit(cache=True)
def estimate_on_grid(p, buf, b, values, arrival_ns, order, dt_ns, t0_ns, model, out):
    """Open-loop run of row ``b`` over a whole recorded/sent signal on the step grid.

    The reference loop of one link direction: at the end of step ``k`` the samples
    with ``a_j <= t_k`` are fed and the estimate for ``t_{k+1}`` is made, so
    ``out[k]`` is the value the receiving site uses at step ``k``
    (``out[0]``: ``initial_value``, or ``model[0]`` for ``model_based``).

    Parameters
    ----------
    values : numpy.ndarray
        Sender samples, shape ``(n,)``, stamped ``t0_ns + j*dt_ns``.
    arrival_ns : numpy.ndarray
        int64 arrivals from ``Channel.schedule`` (``LOST_NS`` for lost).
    order : numpy.ndarray
        ``link.delivery_order(arrival_ns)``.
    dt_ns, t0_ns : int
        Step and time of step 0 [ns].
    model : numpy.ndarray
        Model-copy output at each ``t_k`` (``model_based``; else ignored, e.g. nan).
    out : numpy.ndarray
        Output, shape ``(n,)``.
    """
    n = values.size
    out[0] = model[0] if p.kind == KIND_MODEL_BASED else p.initial_value
    ptr = 0
    for k in range(n - 1):
        ptr = feed_arrived(
            p, buf, b, values, arrival_ns, order, ptr, t0_ns + k * dt_ns, t0_ns, dt_ns
        )
        out[k + 1] = compensator_estimate(p, buf, b, t0_ns + (k + 1) * dt_ns, model[k + 1])
    return out


def allocate_buffers(p: CompensatorKernel, batch: int = 1) -> CompensatorBuffers:
    """Allocate and reset buffers for ``batch`` rows."""
    if int(batch) < 1:
        raise ParameterError('batch', batch, '-', 'an integer >= 1')
    B = int(batch)
    buf = CompensatorBuffers(
        state=np.zeros((B, N_STATE)),
        counters=np.zeros((B, N_COUNTERS), np.int64),
        sample_ns=np.zeros((B, p.ring_size), np.int64),
        sample_value=np.zeros((B, p.ring_size)),
        history_ns=np.zeros((B, p.history_size), np.int64),
        history_value=np.zeros((B, p.history_size)),
        scratch=np.zeros((B, N_SCRATCH)),
    )
    init_buffers(p, buf)
    return buf
