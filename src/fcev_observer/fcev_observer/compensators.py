# SPDX-License-Identifier: Apache-2.0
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
``model_aligned``
    The same copy and residual, aligned with the exchange of an ideal link: the estimate
    for ``t_k`` is the copy's output of step ``k-1`` plus the residual, which is what an
    ideal link delivers when the copy is exact (``docs/compensation.md``).

Timing (``docs/design.md``, "Step and exchange semantics"): at step ``k-1`` the
compensator has received the samples that arrived by ``t_{k-1}`` and
:func:`compensator_estimate` produces the estimate FOR ``t_k``.

Kernels and buffers
-------------------
All computation is in the ``numba.njit`` kernels of
:mod:`fcev_observer.compensator_kernels` (the equations are in its notes), on a batch of
rows held in a :class:`CompensatorBuffers` with the parameters in a
:class:`CompensatorKernel` (from :meth:`CompensatorConfig.kernel`). This module
re-exports them, so ``fcev_observer.compensators`` names every public piece; the thin
Python class :class:`Compensator` (batch of one) runs the same kernels.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from typing import Any

from fcev_common.contract import COMPENSATOR_KINDS, MODEL_COPY_KINDS
from fcev_common.link_health import STAMP_TOLERANCE_NS, VALUE_LIMIT, SignalRange

from . import compensator_kernels
from .compensator_kernels import (
    CT_AHEAD,
    CT_CLOCK_STEPS,
    CT_INVALID,
    CT_LAST_TARGET_NS,
    CT_LATE,
    CT_OUT_OF_RANGE,
    CT_RING_COUNT,
    CT_RING_HEAD,
    CT_SAMPLES,
    CT_STARTED,
    KIND_EXTRAPOLATION,
    KIND_MODEL_ALIGNED,
    KIND_MODEL_BASED,
    KIND_NONE,
    KIND_SLIDING,
    N_COUNTERS,
    N_SCRATCH,
    N_STATE,
    ST_DELAY_S,
    ST_ESTIMATE,
    ST_LAMBDA,
    ST_LAST_DELAY_S,
    ST_RESIDUAL,
    CompensatorBuffers,
    CompensatorKernel,
    allocate_buffers,
    compensator_estimate,
    compensator_receive,
    compensator_reset,
    estimate_on_grid,
    feed_arrived,
    init_buffers,
)
from .errors import CHECKS, ParameterError
from .stability import FASTEST_PRODUCT, STABLE_PRODUCT_MAX, check_gain, is_stable

__all__ = [
    'Compensator',
    'CompensatorConfig',
    'make_compensator',
    *compensator_kernels.__all__,
]


#: Types that keep a history ring (their estimates, or their model copy's outputs).
HISTORY_KINDS: tuple[str, ...] = ('sliding', *MODEL_COPY_KINDS)


# ------------------------------------------------------------------ configuration
def _number(
    d: Mapping[str, Any],
    key: str,
    name: str,
    unit: str,
    lo: float,
    hi: float,
    default: float,
    lo_open: bool = False,
    integer: bool = False,
) -> Any:
    """``d[key]`` (``default`` when absent) checked as ``name.key`` by :data:`CHECKS`."""
    return CHECKS.number(
        d.get(key, default), f'{name}.{key}', unit, lo, hi, low_open=lo_open, integer=integer
    )


_KEYS = (
    'type',
    'lambda',
    'adaptive',
    'lambda_delay_product',
    'order',
    'window',
    'filter_s',
    'delay_filter_s',
    'initial_value',
    'history_s',
    'allow_unstable',
    'low',
    'high',
    'stamp_tolerance_s',
)


@dataclass(frozen=True)
class CompensatorConfig:
    """Validated compensator configuration.

    Built with :meth:`from_dict` from e.g. ``{"type": "sliding", "lambda": 1.0}``.

    Attributes
    ----------
    type : str
        One of :data:`fcev_common.contract.COMPENSATOR_KINDS` (``none``, ``sliding``,
        ``extrapolation``, ``model_based``, ``model_aligned``).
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
        Time constant of the residual low-pass of ``model_based`` and
        ``model_aligned`` [s] (0: hold).
    delay_filter_s : float
        Time constant smoothing the measured delay [s] (0: last value), default 1.0.
    initial_value : float
        Value before the first sample [signal unit], default 0.
    history_s : float
        Estimate/model history kept [s], default 5.0; must exceed the largest delay.
    allow_unstable : bool
        Accept a gain outside the stable range (research use).
    low, high : float
        Accepted range of the signal [signal unit] (``fcev_common.link_health.
        coupling_ranges``), default +-1e9 (``VALUE_LIMIT``): samples outside are dropped,
        estimates clamped.
    stamp_tolerance_s : float
        How far a stamp may lead its arrival [s], default 0.5; also how far behind the
        newest one a stamp must be to count towards a sender clock step.
    name : str
        Name used in error messages.
    """

    type: str = 'none'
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
    low: float = -VALUE_LIMIT
    high: float = VALUE_LIMIT
    stamp_tolerance_s: float = STAMP_TOLERANCE_NS * 1e-9
    name: str = 'compensator'

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, name: str = 'compensator') -> CompensatorConfig:
        """Validate a configuration mapping; errors name the key and its range."""
        d = CHECKS.keys({} if d is None else d, _KEYS, name)
        ctype = CHECKS.choice(d.get('type', 'none'), f'{name}.type', COMPENSATOR_KINDS)
        adaptive = CHECKS.flag(d.get('adaptive', False), f'{name}.adaptive')
        allow = CHECKS.flag(d.get('allow_unstable', False), f'{name}.allow_unstable')
        if allow:
            lam = _number(d, 'lambda', name, '1/s', -1e6, 1e6, 1.0)
            product = _number(
                d, 'lambda_delay_product', name, '-', 0.0, 100.0, FASTEST_PRODUCT, lo_open=True
            )
        else:
            lam = _number(d, 'lambda', name, '1/s', 0.0, 1e6, 1.0, lo_open=True)
            product = _number(
                d,
                'lambda_delay_product',
                name,
                '-',
                0.0,
                STABLE_PRODUCT_MAX,
                FASTEST_PRODUCT,
                lo_open=True,
            )
            if product >= STABLE_PRODUCT_MAX:
                raise ParameterError(
                    f'{name}.lambda_delay_product',
                    product,
                    '-',
                    'a number in (0, pi/2 = 1.5708) (stable range; set '
                    'allow_unstable to exceed it)',
                )
        order = _number(d, 'order', name, '-', 0, 3, 1, integer=True)
        window_default = order + 1
        window = d.get('window')
        if window is not None:
            window = _number(d, 'window', name, '-', order + 1, 10000, window_default, integer=True)
        else:
            window = window_default
        low = _number(d, 'low', name, '-', -1e300, 1e300, -VALUE_LIMIT)
        high = _number(d, 'high', name, '-', -1e300, 1e300, VALUE_LIMIT)
        if high <= low:
            raise ParameterError(
                f'{name}.high', high, '-', f'a number > {name}.low = {low:g} (the range)'
            )
        return cls(
            type=ctype,
            lambda_per_s=lam,
            adaptive=adaptive,
            lambda_delay_product=product,
            order=order,
            window=window,
            filter_s=_number(d, 'filter_s', name, 's', 0.0, 3600.0, 0.0),
            delay_filter_s=_number(d, 'delay_filter_s', name, 's', 0.0, 3600.0, 1.0),
            initial_value=_number(d, 'initial_value', name, '-', -1e300, 1e300, 0.0),
            history_s=_number(d, 'history_s', name, 's', 0.0, 3600.0, 5.0, lo_open=True),
            allow_unstable=allow,
            low=low,
            high=high,
            stamp_tolerance_s=_number(
                d, 'stamp_tolerance_s', name, 's', 0.0, 3600.0, STAMP_TOLERANCE_NS * 1e-9
            ),
            name=name,
        )

    def with_range(self, signal_range: SignalRange) -> CompensatorConfig:
        """This configuration with the accepted range of its signal (``coupling_ranges``)."""
        low, high = float(signal_range.low), float(signal_range.high)
        if not low < high:
            raise ParameterError(f'{self.name}.high', high, '-', f'a number > low = {low:g}')
        return replace(self, low=low, high=high)

    def as_dict(self) -> dict[str, Any]:
        """Configuration mapping (keys as accepted by :meth:`from_dict`)."""
        d = asdict(self)
        d.pop('name')
        d['lambda'] = d.pop('lambda_per_s')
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
        if self.type in HISTORY_KINDS and delay_s >= self.history_s:
            raise ParameterError(
                f'{self.name}.history_s', self.history_s, 's', f'a number > the delay {delay_s:g} s'
            )
        if self.type == 'sliding' and not self.adaptive:
            check_gain(self.lambda_per_s, delay_s, self.allow_unstable, f'{self.name}.lambda')

    def kernel(self, dt_s: float) -> CompensatorKernel:
        """Kernel parameters for a receiver step ``dt_s`` [s] (sizes the history)."""
        dt = CHECKS.number(dt_s, 'dt_s', 's', 0.0, 10.0, low_open=True)
        history = int(math.ceil(self.history_s / dt)) + 2
        return CompensatorKernel(
            kind=COMPENSATOR_KINDS.index(self.type),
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
            history_size=history if self.type in HISTORY_KINDS else 2,
            low=float(self.low),
            high=float(self.high),
            stamp_tolerance_s=float(self.stamp_tolerance_s),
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

    def __init__(
        self, config: CompensatorConfig, dt_s: float, delay_s: float | None = None
    ) -> None:
        if not isinstance(config, CompensatorConfig):
            raise TypeError('config must be a CompensatorConfig (use CompensatorConfig.from_dict)')
        config.validate_for_delay(delay_s)
        self.config = config
        self.kernel = config.kernel(dt_s)
        self.buffers = allocate_buffers(self.kernel, 1)

    def reset(self) -> None:
        """Forget all samples and history."""
        compensator_reset(self.kernel, self.buffers, 0)

    def set_gain(self, lambda_per_s: float) -> None:
        """Gain lambda [1/s] from the next estimate on (a change while running).

        The caller checks it (:meth:`CompensatorConfig.validate_for_delay`); in the
        adaptive mode the gain in use stays ``lambda_delay_product / t_d``.
        """
        self.config = replace(self.config, lambda_per_s=float(lambda_per_s))
        self.kernel = self.kernel._replace(lambda_per_s=float(lambda_per_s))
        if not self.kernel.adaptive:
            self.buffers.state[0, ST_LAMBDA] = float(lambda_per_s)

    def switched(self, config: CompensatorConfig) -> Compensator:
        """A compensator of ``config`` that takes over from this one while running.

        It starts from this one's last estimate (its ``initial_value``), holds the
        samples this one holds (the newest ones its buffer takes), its measured delay,
        its counters and its time line, so the estimate continues without a jump to the
        initial value; a ``sliding`` or ``model_based`` successor builds its history
        from the switch on. The caller checks ``config`` for the delay.
        """
        old_state, old_counters = self.buffers.state[0], self.buffers.counters[0]
        new = Compensator(
            replace(config, initial_value=float(old_state[ST_ESTIMATE])), self.kernel.dt_s
        )
        size = self.buffers.sample_ns.shape[1]
        count, head = int(old_counters[CT_RING_COUNT]), int(old_counters[CT_RING_HEAD])
        delay_ns = round(old_state[ST_LAST_DELAY_S] * 1e9) if count else 0
        for i in range(count):  # oldest first
            j = (head - count + 1 + i) % size
            stamp = int(self.buffers.sample_ns[0, j])
            new.receive(float(self.buffers.sample_value[0, j]), stamp, stamp + delay_ns)
        for column in (ST_DELAY_S, ST_LAST_DELAY_S):
            new.buffers.state[0, column] = old_state[column]
        counted = (CT_SAMPLES, CT_LATE, CT_INVALID, CT_OUT_OF_RANGE, CT_AHEAD, CT_CLOCK_STEPS)
        for column in (*counted, CT_STARTED, CT_LAST_TARGET_NS):
            new.buffers.counters[0, column] = old_counters[column]
        return new

    def receive(self, value: float, stamp_ns: int, arrival_ns: int) -> bool:
        """Hand over a received sample; False if dropped (late, NaN/inf, out of range or
        stamped too far ahead)."""
        return (
            compensator_receive(
                self.kernel, self.buffers, 0, float(value), int(stamp_ns), int(arrival_ns)
            )
            == 1
        )

    def estimate(self, target_ns: int, model_now: float = math.nan) -> float:
        """Estimate for ``target_ns`` [ns] (``model_now``: model copy at the target)."""
        if self.config.type in MODEL_COPY_KINDS and not math.isfinite(model_now):
            raise ParameterError(
                f'{self.config.name}.model_now',
                model_now,
                '-',
                f"a finite float ({self.config.type} needs the model copy's output)",
            )
        return float(
            compensator_estimate(self.kernel, self.buffers, 0, int(target_ns), float(model_now))
        )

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
        """True while gain*measured delay is inside (0, pi/2) (always True without a gain).

        False while the newest sample arrived before its stamp (the sender's clock is
        ahead: the delay cannot be measured, so stability cannot be confirmed).
        """
        if self.kernel.kind != KIND_SLIDING:
            return True
        if self.buffers.state[0, ST_LAST_DELAY_S] < 0.0:
            return False
        if not math.isfinite(self.delay_s) or self.delay_s <= 0:
            return True
        return is_stable(self.gain_per_s, self.delay_s)

    def status(self) -> dict[str, Any]:
        """Fields of ``fcev_msgs/ObserverStatus`` (except header and gaps)."""
        c = self.buffers.counters[0]
        gain = self.gain_per_s
        delay = self.delay_s
        return {
            'compensator': self.config.type,
            'gain': gain,
            'delay': delay,
            'gain_delay_product': gain * delay if math.isfinite(delay) else math.nan,
            'stable': self.stable,
            'samples': int(c[CT_SAMPLES]),
            'late': int(c[CT_LATE]),
            'invalid': int(c[CT_INVALID]),
            'out_of_range': int(c[CT_OUT_OF_RANGE]),
            'ahead': int(c[CT_AHEAD]),
            'clock_steps': int(c[CT_CLOCK_STEPS]),
        }


def make_compensator(
    config: CompensatorConfig | Mapping[str, Any],
    dt_s: float,
    delay_s: float | None = None,
    name: str = 'compensator',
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
