"""Delay compensators: one instance per received coupling signal.

Types (``CompensatorConfig.type``):

``none``
    Zero-order hold of the newest received sample (the raw delayed signal).
``sliding``
    The study's sliding-surface observer
    ``dx_hat/dt(t) = xdot_d(t - t_d) - lambda*(x_hat(t - t_d) - x_d(t - t_d))``.
``extrapolation``
    Model-free polynomial predictor (order 0..3, least squares over the last
    ``window`` samples) evaluated at the target time.
``model_based``
    A local copy of the remote subsystem's model (supplied by the caller every step as
    ``model_now``) corrected by the delayed residual ``x_d(t_s) - x_model(t_s)``.

Timing (``docs/design.md``, "Step and exchange semantics"): at step ``k-1`` the
compensator has received the samples that arrived by ``t_{k-1}`` and
:func:`compensator_estimate` produces the estimate FOR ``t_k``.

Kernels and buffers
-------------------
All computation is in ``numba.njit(cache=True)`` functions on a batch of ``B`` rows:
:func:`compensator_receive` and :func:`compensator_estimate` work on row ``b`` of a
:class:`CompensatorBuffers` (arrays of shape ``(B, ...)``) with the parameters in a
:class:`CompensatorKernel` named tuple (from :meth:`CompensatorConfig.kernel`). They can
be called from another njit function (the offline engine's time loop). The thin
Python class :class:`Compensator` (batch of one) runs the same kernels.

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

Model-based: the residual ``r = x_s - x_model(t_s)`` (model history at the stamp) is
held (``filter_s = 0``) or low-pass filtered with time constant ``filter_s``; the
estimate is ``x_model(t_k) + r_f``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numba
import numpy as np

from .errors import ParameterError
from .stability import FASTEST_PRODUCT, STABLE_PRODUCT_MAX, check_gain, is_stable

__all__ = [
    "COMPENSATOR_TYPES",
    "CT_INVALID",
    "CT_LATE",
    "CT_SAMPLES",
    "Compensator",
    "CompensatorBuffers",
    "CompensatorConfig",
    "CompensatorKernel",
    "KIND_EXTRAPOLATION",
    "KIND_MODEL_BASED",
    "KIND_NONE",
    "KIND_SLIDING",
    "ST_DELAY_S",
    "ST_ESTIMATE",
    "ST_LAMBDA",
    "ST_RESIDUAL",
    "allocate_buffers",
    "compensator_estimate",
    "compensator_receive",
    "compensator_reset",
    "estimate_on_grid",
    "feed_arrived",
    "init_buffers",
    "make_compensator",
]

COMPENSATOR_TYPES = ("none", "sliding", "extrapolation", "model_based")
KIND_NONE = 0
KIND_SLIDING = 1
KIND_EXTRAPOLATION = 2
KIND_MODEL_BASED = 3

# float state columns
ST_ESTIMATE = 0       # last estimate [signal unit]
ST_LAMBDA = 1         # gain in use [1/s] (engine may set it per row before the run)
ST_DELAY_S = 2        # smoothed measured delay arrival - stamp [s]
ST_LAST_DELAY_S = 3   # last measured delay [s]
ST_RESIDUAL = 4       # filtered model residual [signal unit]
ST_USED_VALUE = 5     # sliding: value of the newest sample at the previous estimate
N_STATE = 6
STATE_NAMES = ("estimate", "lambda", "delay", "last_delay", "residual", "used_value")

# int64 counter columns
CT_SAMPLES = 0        # accepted samples
CT_RING_COUNT = 1
CT_RING_HEAD = 2
CT_HIST_COUNT = 3
CT_HIST_HEAD = 4
CT_LAST_TARGET_NS = 5
CT_LATE = 6           # dropped: stamp not newer than the newest accepted one
CT_INVALID = 7        # dropped: NaN/inf value
CT_USED_STAMP_NS = 8  # stamp of the newest sample at the previous estimate (sliding,
                      # model_based: the sample last used for the residual)
CT_STARTED = 9        # estimate called at least once
CT_HIST_MISSES = 10   # lookups older than the history kept
N_COUNTERS = 11
COUNTER_NAMES = ("samples", "ring_count", "ring_head", "hist_count", "hist_head",
                 "last_target_ns", "late", "invalid", "used_stamp_ns", "started",
                 "history_misses")
N_SCRATCH = 32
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


@numba.njit(cache=True)
def compensator_receive(p, buf, b, value, stamp_ns, arrival_ns):
    """Hand one received sample to row ``b``.

    Parameters
    ----------
    p : CompensatorKernel
    buf : CompensatorBuffers
    b : int
        Row.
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
        -1 dropped as invalid (NaN/inf).
    """
    if not np.isfinite(value):
        buf.counters[b, CT_INVALID] += 1
        return -1
    count = buf.counters[b, CT_RING_COUNT]
    head = buf.counters[b, CT_RING_HEAD]
    if count > 0 and stamp_ns <= buf.sample_ns[b, head]:
        buf.counters[b, CT_LATE] += 1
        return 0
    delay_s = (arrival_ns - stamp_ns) * 1e-9
    buf.state[b, ST_LAST_DELAY_S] = delay_s
    if count == 0 or not np.isfinite(buf.state[b, ST_DELAY_S]):
        buf.state[b, ST_DELAY_S] = delay_s
    else:
        if p.delay_filter_s > 0.0:
            alpha = 1.0 - math.exp(-(stamp_ns - buf.sample_ns[b, head]) * 1e-9 / p.delay_filter_s)
        else:
            alpha = 1.0
        buf.state[b, ST_DELAY_S] += alpha * (delay_s - buf.state[b, ST_DELAY_S])
    if p.adaptive != 0:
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


@numba.njit(cache=True)
def _history_push(buf, b, t_ns, value):
    size = buf.history_ns.shape[1]
    head = (buf.counters[b, CT_HIST_HEAD] + 1) % size
    buf.history_ns[b, head] = t_ns
    buf.history_value[b, head] = value
    buf.counters[b, CT_HIST_HEAD] = head
    if buf.counters[b, CT_HIST_COUNT] < size:
        buf.counters[b, CT_HIST_COUNT] += 1


@numba.njit(cache=True)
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
    lo = 0            # history_ns[first + lo] <= t_ns
    hi = count - 1    # history_ns[first + hi] > t_ns
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if buf.history_ns[b, (first + mid) % size] <= t_ns:
            lo = mid
        else:
            hi = mid
    i0 = (first + lo) % size
    i1 = (first + hi) % size
    t0 = buf.history_ns[b, i0]
    t1 = buf.history_ns[b, i1]
    v0 = buf.history_value[b, i0]
    if t1 == t0:
        return v0
    w = (t_ns - t0) / (t1 - t0)
    return v0 + w * (buf.history_value[b, i1] - v0)


@numba.njit(cache=True)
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
            pr = tau ** r
            s[b, n * n + r] += pr * x
            for c in range(n):
                s[b, r * n + c] += pr * tau ** c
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


@numba.njit(cache=True)
def compensator_estimate(p, buf, b, target_ns, model_now):
    """Estimate of the remote signal FOR ``target_ns`` from the samples received so far.

    Call once per receiver step (at step ``k-1`` with ``target_ns = t_k``), after the
    samples that arrived by ``t_{k-1}`` were given to :func:`compensator_receive`.

    Parameters
    ----------
    p : CompensatorKernel
    buf : CompensatorBuffers
    b : int
        Row.
    target_ns : int
        Time the estimate is for [ns].
    model_now : float
        Local model copy's output at ``target_ns`` (``model_based`` only; ignored by
        the other types, pass ``nan``).

    Returns
    -------
    float
        Estimate [signal unit] (also stored in ``state[b, ST_ESTIMATE]``).
    """
    started = buf.counters[b, CT_STARTED] != 0
    last_target = buf.counters[b, CT_LAST_TARGET_NS]
    if started and target_ns <= last_target:
        # clock did not advance: nothing to integrate, keep the last estimate
        if p.kind == KIND_MODEL_BASED:
            return model_now + buf.state[b, ST_RESIDUAL]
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
        _history_push(buf, b, target_ns, y)
    elif kind == KIND_EXTRAPOLATION:
        y = _extrapolate(p, buf, b, target_ns)
    else:
        _history_push(buf, b, target_ns, model_now)
        if count > 0:
            t_s = buf.sample_ns[b, head]
            used = buf.counters[b, CT_USED_STAMP_NS]
            if t_s > used:
                hsize = buf.history_ns.shape[1]
                oldest = (buf.counters[b, CT_HIST_HEAD] - buf.counters[b, CT_HIST_COUNT] + 1) % hsize
                x_model_s = _history_at(buf, b, t_s, buf.history_value[b, oldest])
                r = buf.sample_value[b, head] - x_model_s
                if p.filter_s > 0.0 and used != _NO_STAMP:
                    alpha = 1.0 - math.exp(-(t_s - used) * 1e-9 / p.filter_s)
                else:
                    alpha = 1.0
                buf.state[b, ST_RESIDUAL] += alpha * (r - buf.state[b, ST_RESIDUAL])
                buf.counters[b, CT_USED_STAMP_NS] = t_s
        y = model_now + buf.state[b, ST_RESIDUAL]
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
        ptr = feed_arrived(p, buf, b, values, arrival_ns, order, ptr, t0_ns + k * dt_ns, t0_ns, dt_ns)
        out[k + 1] = compensator_estimate(p, buf, b, t0_ns + (k + 1) * dt_ns, model[k + 1])
    return out


def allocate_buffers(p: CompensatorKernel, batch: int = 1) -> CompensatorBuffers:
    """Allocate and reset buffers for ``batch`` rows."""
    if int(batch) < 1:
        raise ParameterError("batch", batch, "-", "an integer >= 1")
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


# ------------------------------------------------------------------ configuration
def _number(d: Mapping[str, Any], key: str, name: str, unit: str, lo: float, hi: float,
            default: float, lo_open: bool = False, integer: bool = False) -> float:
    value = d.get(key, default)
    kind = "an integer" if integer else "a float"
    allowed = f"{kind} in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
    bad = isinstance(value, bool) or value is None
    if integer and not bad and not isinstance(value, (int, np.integer)):
        bad = True
    if not bad:
        try:
            x = float(value)
        except (TypeError, ValueError):
            bad = True
    if bad or not math.isfinite(x) or x < lo or x > hi or (lo_open and x == lo):
        raise ParameterError(f"{name}.{key}", value, unit, allowed)
    return int(x) if integer else x


_KEYS = ("type", "lambda", "adaptive", "lambda_delay_product", "order", "window",
         "filter_s", "delay_filter_s", "initial_value", "history_s", "allow_unstable")


@dataclass(frozen=True)
class CompensatorConfig:
    """Validated compensator configuration.

    Built with :meth:`from_dict` from e.g. ``{"type": "sliding", "lambda": 1.0}``.

    Attributes
    ----------
    type : str
        ``none``, ``sliding``, ``extrapolation`` or ``model_based``.
    lambda_per_s : float
        Observer gain lambda [1/s] (``sliding``; dict key ``lambda``), default 1.0.
    adaptive : bool
        Delay-adaptive gain ``lambda = lambda_delay_product / t_d_meas`` (``sliding``).
    lambda_delay_product : float
        Target lambda*t_d of the adaptive mode [-], in (0, pi/2); default 1/e.
    order : int
        Polynomial order of ``extrapolation`` [-], 0..3; default 1.
    window : int
        Samples fitted by ``extrapolation`` [-], >= order+1 (default order+1: the
        polynomial through the last samples; more: least squares).
    filter_s : float
        Time constant of the residual low-pass of ``model_based`` [s] (0: hold).
    delay_filter_s : float
        Time constant smoothing the measured delay [s] (0: last value), default 1.0.
    initial_value : float
        Value before the first sample [signal unit], default 0.
    history_s : float
        Estimate/model history kept [s], default 5.0; must exceed the largest delay.
    allow_unstable : bool
        Accept a gain outside the stable range (research use).
    name : str
        Name used in error messages.
    """

    type: str = "none"
    lambda_per_s: float = 1.0
    adaptive: bool = False
    lambda_delay_product: float = FASTEST_PRODUCT
    order: int = 1
    window: int = 2
    filter_s: float = 0.0
    delay_filter_s: float = 1.0
    initial_value: float = 0.0
    history_s: float = 5.0
    allow_unstable: bool = False
    name: str = "compensator"

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, name: str = "compensator") -> CompensatorConfig:
        """Validate a configuration mapping; errors name the key and its range."""
        d = {} if d is None else d
        if not isinstance(d, Mapping):
            raise ParameterError(name, d, "-", "a mapping (dict)")
        for key in d:
            if key not in _KEYS:
                raise ParameterError(f"{name}.{key}", d[key], "-", f"one of the keys {', '.join(_KEYS)}")
        ctype = d.get("type", "none")
        if ctype not in COMPENSATOR_TYPES:
            raise ParameterError(f"{name}.type", ctype, "-", f"one of {', '.join(COMPENSATOR_TYPES)}")
        flags = {}
        for key in ("adaptive", "allow_unstable"):
            value = d.get(key, False)
            if not isinstance(value, (bool, np.bool_)):
                raise ParameterError(f"{name}.{key}", value, "-", "true or false")
            flags[key] = bool(value)
        allow = flags["allow_unstable"]
        if allow:
            lam = _number(d, "lambda", name, "1/s", -1e6, 1e6, 1.0)
            product = _number(d, "lambda_delay_product", name, "-", 0.0, 100.0, FASTEST_PRODUCT, lo_open=True)
        else:
            lam = _number(d, "lambda", name, "1/s", 0.0, 1e6, 1.0, lo_open=True)
            product = _number(d, "lambda_delay_product", name, "-", 0.0, STABLE_PRODUCT_MAX,
                              FASTEST_PRODUCT, lo_open=True)
            if product >= STABLE_PRODUCT_MAX:
                raise ParameterError(f"{name}.lambda_delay_product", product, "-",
                                     "a float in (0, pi/2 = 1.5708) (stable range; set allow_unstable to exceed it)")
        order = _number(d, "order", name, "-", 0, 3, 1, integer=True)
        window_default = order + 1
        window = d.get("window")
        window = window_default if window is None else _number(d, "window", name, "-", order + 1, 10000, window_default, integer=True)
        return cls(
            type=ctype,
            lambda_per_s=lam,
            adaptive=flags["adaptive"],
            lambda_delay_product=product,
            order=order,
            window=window,
            filter_s=_number(d, "filter_s", name, "s", 0.0, 3600.0, 0.0),
            delay_filter_s=_number(d, "delay_filter_s", name, "s", 0.0, 3600.0, 1.0),
            initial_value=_number(d, "initial_value", name, "-", -1e300, 1e300, 0.0),
            history_s=_number(d, "history_s", name, "s", 0.0, 3600.0, 5.0, lo_open=True),
            allow_unstable=allow,
            name=name,
        )

    def as_dict(self) -> dict[str, Any]:
        """Configuration mapping (keys as accepted by :meth:`from_dict`)."""
        d = asdict(self)
        d.pop("name")
        d["lambda"] = d.pop("lambda_per_s")
        return d

    def validate_for_delay(self, delay_s: float) -> None:
        """Refuse a sliding-observer gain outside the stable range for ``delay_s`` [s].

        Raises
        ------
        UnstableGainError
            ``lambda*delay_s`` not in (0, pi/2) and ``allow_unstable`` false.
        ParameterError
            ``history_s`` shorter than the delay.
        """
        if delay_s is None:
            return
        if self.type in ("sliding", "model_based") and delay_s >= self.history_s:
            raise ParameterError(f"{self.name}.history_s", self.history_s, "s",
                                 f"a float > the delay {delay_s:g} s")
        if self.type == "sliding" and not self.adaptive:
            check_gain(self.lambda_per_s, delay_s, self.allow_unstable, f"{self.name}.lambda")

    def kernel(self, dt_s: float) -> CompensatorKernel:
        """Kernel parameters for a receiver step ``dt_s`` [s] (sizes the history)."""
        try:
            dt = float(dt_s)
        except (TypeError, ValueError):
            raise ParameterError("dt_s", dt_s, "s", "a float in (0, 10]") from None
        if not math.isfinite(dt) or dt <= 0.0 or dt > 10.0:
            raise ParameterError("dt_s", dt_s, "s", "a float in (0, 10]")
        history = int(math.ceil(self.history_s / dt)) + 2
        return CompensatorKernel(
            kind=COMPENSATOR_TYPES.index(self.type),
            lambda_per_s=float(self.lambda_per_s),
            adaptive=int(self.adaptive),
            lambda_delay_product=float(self.lambda_delay_product),
            order=int(self.order),
            window=int(self.window),
            filter_s=float(self.filter_s),
            delay_filter_s=float(self.delay_filter_s),
            initial_value=float(self.initial_value),
            dt_s=dt,
            ring_size=max(int(self.window), 2) + 1,
            history_size=history if self.type in ("sliding", "model_based") else 2,
        )


# ------------------------------------------------------------------- Python face
class Compensator:
    """One compensator instance (batch of one) over the njit kernels.

    Parameters
    ----------
    config : CompensatorConfig
        Validated configuration.
    dt_s : float
        Receiver step [s] (first integration step and history sizing).
    delay_s : float, optional
        Configured delay [s]; if given, the gain is checked against its stable range.
    """

    def __init__(self, config: CompensatorConfig, dt_s: float, delay_s: float | None = None) -> None:
        if not isinstance(config, CompensatorConfig):
            raise TypeError("config must be a CompensatorConfig (use CompensatorConfig.from_dict)")
        config.validate_for_delay(delay_s)
        self.config = config
        self.kernel = config.kernel(dt_s)
        self.buffers = allocate_buffers(self.kernel, 1)

    def reset(self) -> None:
        """Forget all samples and history."""
        compensator_reset(self.kernel, self.buffers, 0)

    def receive(self, value: float, stamp_ns: int, arrival_ns: int) -> bool:
        """Hand over a received sample; False if dropped (late or NaN/inf)."""
        return compensator_receive(self.kernel, self.buffers, 0, float(value), int(stamp_ns), int(arrival_ns)) == 1

    def estimate(self, target_ns: int, model_now: float = math.nan) -> float:
        """Estimate for ``target_ns`` [ns] (``model_now``: model copy at the target)."""
        if self.kernel.kind == KIND_MODEL_BASED and not math.isfinite(model_now):
            raise ParameterError(f"{self.config.name}.model_now", model_now, "-",
                                 "a finite float (model_based needs the model copy's output)")
        return float(compensator_estimate(self.kernel, self.buffers, 0, int(target_ns), float(model_now)))

    @property
    def gain_per_s(self) -> float:
        """Gain lambda in use [1/s] (0 for types without a gain)."""
        return float(self.buffers.state[0, ST_LAMBDA]) if self.kernel.kind == KIND_SLIDING else 0.0

    @property
    def delay_s(self) -> float:
        """Smoothed measured delay (arrival - stamp) [s], nan before the first sample."""
        return float(self.buffers.state[0, ST_DELAY_S])

    @property
    def stable(self) -> bool:
        """True while gain*measured delay is inside (0, pi/2) (always True without a gain)."""
        if self.kernel.kind != KIND_SLIDING or not math.isfinite(self.delay_s) or self.delay_s <= 0:
            return True
        return is_stable(self.gain_per_s, self.delay_s)

    def status(self) -> dict[str, Any]:
        """Fields of ``fcev_msgs/ObserverStatus`` (except header and gaps)."""
        c = self.buffers.counters[0]
        gain = self.gain_per_s
        delay = self.delay_s
        return {
            "compensator": self.config.type,
            "gain": gain,
            "delay": delay,
            "gain_delay_product": gain * delay if math.isfinite(delay) else math.nan,
            "stable": self.stable,
            "samples": int(c[CT_SAMPLES]),
            "late": int(c[CT_LATE]),
            "invalid": int(c[CT_INVALID]),
        }


def make_compensator(
    config: CompensatorConfig | Mapping[str, Any],
    dt_s: float,
    delay_s: float | None = None,
    name: str = "compensator",
) -> Compensator:
    """Build a :class:`Compensator` from a configuration (mapping or dataclass).

    Parameters
    ----------
    config : CompensatorConfig or mapping
        E.g. ``{"type": "sliding", "lambda": 1.0}``.
    dt_s : float
        Receiver step [s].
    delay_s : float, optional
        Configured one-way delay [s]; a non-adaptive sliding gain outside
        ``(0, pi/(2*delay_s))`` is refused unless ``allow_unstable``.
    name : str
        Name in error messages when ``config`` is a mapping.
    """
    if not isinstance(config, CompensatorConfig):
        config = CompensatorConfig.from_dict(config, name)
    return Compensator(config, dt_s, delay_s)
