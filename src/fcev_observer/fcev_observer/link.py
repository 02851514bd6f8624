# SPDX-License-Identifier: Apache-2.0
"""Internet link model for one direction of the coupling: delay, jitter, trace, loss.

One core, two faces:

* event face for the relay node: :meth:`Channel.send` ``(stamp_ns) -> arrival_ns | None``;
* grid face for the offline engine: :meth:`Channel.schedule`
  ``(n_samples, dt_ns, t0_ns=0) -> arrival_ns`` (int64, :data:`LOST_NS` for a lost
  sample), with :func:`newest_usable`, :func:`delivery_order` and
  :func:`usable_step` giving what a receiver may use at each step.

Both faces draw the per-sample delays and losses from the same seeded streams in the
same blocks, so for the same seed and the same sequence of samples (stamps
``t0_ns + j*dt_ns``) they give identical arrival times.

Notes
-----
Delay of sample ``j`` (stamp ``t_j``):

* ``constant``: ``d_j = delay_s``;
* ``jitter``: ``d_j = max(0, delay_s + J_j)`` with ``J_j`` i.i.d. from
  ``uniform(low_s, high_s)``, ``normal(mean_s, std_s)`` or ``gamma(shape, scale_s)``
  (``shifted_gamma``: ``delay_s`` is the shift, i.e. the minimum delay; mean
  ``delay_s + shape*scale_s``, standard deviation ``sqrt(shape)*scale_s``);
* ``trace``: ``d_j = trace[j mod len(trace)]`` (``loop: false`` holds the last value).

Arrival ``a_j = t_j + d_j``; with order kept (``reorder: false``)
``a_j = max(a_j, a_prev)`` where ``a_prev`` is the arrival of the previous delivered
sample. Loss: Bernoulli (sample lost with probability ``rate``) or Gilbert-Elliott (a
two-state Markov chain, state updated before each sample with ``p_good_to_bad`` /
``p_bad_to_good``, then the sample is lost with ``loss_in_good`` / ``loss_in_bad``;
the chain starts in the good state; mean bad-state sojourn ``1/p_bad_to_good``
samples; stationary loss rate ``(p_gb*loss_in_bad + p_bg*loss_in_good)/(p_gb+p_bg)``).
Lost samples never arrive and do not hold back later ones.

Random numbers: ``numpy.random.Generator(PCG64)`` seeded from
``SeedSequence(seed).spawn(2)`` (one stream for delays, one for losses), drawn in
blocks of :data:`BLOCK_SIZE` samples.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from functools import partial
from pathlib import Path
from typing import Any

import numba
import numpy as np

from fcev_common.checks import param, param_in

from .errors import CHECKS, ParameterError
from .trace import TRACE_FORMATS, TRACE_UNITS, load_trace

__all__ = [
    'BLOCK_SIZE',
    'Channel',
    'JitterConfig',
    'LOST_NS',
    'LinkConfig',
    'LossConfig',
    'TraceConfig',
    'delivery_order',
    'newest_usable',
    'usable_step',
]

#: Arrival sentinel of a lost sample on the grid face (int64 max: never "arrived").
LOST_NS = np.iinfo(np.int64).max
#: Samples drawn per random block (both faces use the same blocks).
BLOCK_SIZE = 4096

LINK_MODELS = ('constant', 'jitter', 'trace')
JITTER_DISTRIBUTIONS = ('uniform', 'normal', 'shifted_gamma')
LOSS_MODELS = ('none', 'bernoulli', 'gilbert_elliott')
#: Largest delay, jitter bound and jitter standard deviation [s].
_MAX_DELAY_S = 3600.0


def _keys(d: Any, config: type, name: str) -> Mapping[str, Any]:
    """``d`` if it is a mapping whose keys are fields of the dataclass ``config``."""
    return CHECKS.keys(d, tuple(f.name for f in fields(config) if f.name != 'name'), name)


# --------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class JitterConfig:
    """Random part ``J`` added to the base delay (model ``jitter``).

    Attributes
    ----------
    distribution : str
        ``uniform``, ``normal`` or ``shifted_gamma``.
    low_s, high_s : float
        Bounds of ``J`` for ``uniform`` [s]; given ``std_s`` instead, ``+-sqrt(3)*std_s``.
    mean_s : float
        Mean of ``J`` for ``normal`` [s] (default 0).
    std_s : float
        Standard deviation of ``J`` [s] (``normal``; ``uniform`` and ``shifted_gamma``
        as an alternative to their own parameters).
    shape : float
        Gamma shape ``k`` [-] (``shifted_gamma``).
    scale_s : float
        Gamma scale ``theta`` [s] (``shifted_gamma``; or from ``std_s/sqrt(shape)``).
    """

    distribution: str = 'normal'
    low_s: float = param(0.0, 's', -_MAX_DELAY_S, _MAX_DELAY_S)
    high_s: float = param(0.0, 's', -_MAX_DELAY_S, _MAX_DELAY_S)
    mean_s: float = param(0.0, 's', -_MAX_DELAY_S, _MAX_DELAY_S)
    std_s: float = param(0.0, 's', 0.0, _MAX_DELAY_S)
    shape: float = param(1.0, '-', 0.0, 1e6, low_open=True)
    scale_s: float = param(0.0, 's', 0.0, _MAX_DELAY_S, low_open=True)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], name: str = 'link.jitter') -> JitterConfig:
        """Validate a mapping; each value is checked against the range its field declares."""
        d = _keys(d, cls, name)
        dist = CHECKS.choice(d.get('distribution'), f'{name}.distribution', JITTER_DISTRIBUTIONS)
        value = partial(CHECKS.declared, cls, d, section=name)
        if dist == 'uniform':
            if d.get('low_s') is None and d.get('high_s') is None:
                std = value('std_s')
                low, high = -math.sqrt(3.0) * std, math.sqrt(3.0) * std
            else:
                high = value('high_s')
                low = value('low_s', default=-high)
                CHECKS.number(
                    low, f'{name}.low_s', 's', -_MAX_DELAY_S, high, why=f'at most {name}.high_s'
                )
                std = (high - low) / math.sqrt(12.0)
            return cls(dist, low_s=low, high_s=high, mean_s=0.5 * (low + high), std_s=std)
        if dist == 'normal':
            return cls(dist, mean_s=value('mean_s', default=0.0), std_s=value('std_s'))
        shape = value('shape')
        if d.get('scale_s') is None and d.get('std_s') is not None:
            scale = value('std_s', low_open=True) / math.sqrt(shape)
        else:
            scale = value('scale_s', why='or give std_s')
        return cls(
            dist, shape=shape, scale_s=scale, mean_s=shape * scale, std_s=math.sqrt(shape) * scale
        )

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` values of ``J`` [s]."""
        if self.distribution == 'uniform':
            return rng.uniform(self.low_s, self.high_s, n)
        if self.distribution == 'normal':
            return rng.normal(self.mean_s, self.std_s, n)
        return rng.gamma(self.shape, self.scale_s, n)


@dataclass(frozen=True)
class TraceConfig:
    """Trace replay (model ``trace``).

    Attributes
    ----------
    file : str
        Path of the trace file (relative paths are taken from ``base_dir``).
    format : str
        ``one_way``, ``rtt`` (one-way = RTT/2) or ``ping`` (plain ``ping`` output).
    unit : str
        ``s``, ``ms`` or ``us`` for ``one_way``/``rtt`` files.
    loop : bool
        Restart the trace when it is exhausted (else hold its last delay).
    """

    file: str
    format: str = 'one_way'
    unit: str = 's'
    loop: bool = True

    @classmethod
    def from_dict(
        cls, d: Mapping[str, Any], name: str = 'link.trace', base_dir: str | Path | None = None
    ) -> TraceConfig:
        d = _keys(d, cls, name)
        file = d.get('file')
        if not isinstance(file, (str, Path)) or not str(file):
            raise ParameterError(f'{name}.file', file, '-', 'a path to a trace file')
        path = Path(file)
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
        fmt = CHECKS.choice(d.get('format', 'one_way'), f'{name}.format', TRACE_FORMATS)
        unit = CHECKS.choice(d.get('unit', 's'), f'{name}.unit', tuple(TRACE_UNITS))
        return cls(str(path), fmt, unit, CHECKS.flag(d.get('loop', True), f'{name}.loop'))


@dataclass(frozen=True)
class LossConfig:
    """Packet loss model.

    Attributes
    ----------
    model : str
        ``none``, ``bernoulli`` or ``gilbert_elliott``.
    rate : float
        Bernoulli loss probability [-].
    p_good_to_bad, p_bad_to_good : float
        Gilbert-Elliott transition probabilities per sample [-].
    loss_in_good, loss_in_bad : float
        Loss probability in the good / bad state [-] (defaults 0 and 1).
    """

    model: str = 'none'
    rate: float = param_in(0.0, '-', 'a number in [0, 1]')
    p_good_to_bad: float = param_in(0.0, '-', 'a number in [0, 1]')
    p_bad_to_good: float = param_in(1.0, '-', 'a number in (0, 1]')
    loss_in_good: float = param_in(0.0, '-', 'a number in [0, 1]')
    loss_in_bad: float = param_in(1.0, '-', 'a number in [0, 1]')

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], name: str = 'link.loss') -> LossConfig:
        """Validate a mapping; each value is checked against the range its field declares."""
        d = _keys(d, cls, name)
        model = CHECKS.choice(d.get('model', 'none'), f'{name}.model', LOSS_MODELS)
        if model == 'none':
            return cls()
        value = partial(CHECKS.declared, cls, d, section=name)
        if model == 'bernoulli':
            return cls(model, rate=value('rate'))
        return cls(
            model,
            p_good_to_bad=value('p_good_to_bad'),
            p_bad_to_good=value('p_bad_to_good'),
            loss_in_good=value('loss_in_good', default=0.0),
            loss_in_bad=value('loss_in_bad', default=1.0),
        )

    @property
    def mean_loss_rate(self) -> float:
        """Long-run fraction of lost samples [-]."""
        if self.model == 'none':
            return 0.0
        if self.model == 'bernoulli':
            return self.rate
        gb, bg = self.p_good_to_bad, self.p_bad_to_good
        return (gb * self.loss_in_bad + bg * self.loss_in_good) / (gb + bg)


@dataclass(frozen=True)
class LinkConfig:
    """Validated link configuration of one direction.

    Build it with :meth:`from_dict` from e.g.
    ``{"model": "jitter", "delay_s": 0.25, "jitter": {"distribution": "normal",
    "std_s": 0.02}, "loss": {"model": "bernoulli", "rate": 0.01}, "reorder": false,
    "seed": 1}``.

    Attributes
    ----------
    model : str
        ``constant``, ``jitter`` or ``trace``.
    delay_s : float
        Base one-way delay [s] in [0, 3600] (ignored by ``trace``).
    jitter : JitterConfig or None
        Random delay part (model ``jitter``).
    trace : TraceConfig or None
        Trace to replay (model ``trace``).
    loss : LossConfig
        Loss model.
    reorder : bool
        Allow a late sample to be overtaken (default false: order kept).
    seed : int
        Seed of the random streams, >= 0.
    name : str
        Name used in error messages (e.g. ``link.site1_to_site2``).
    """

    model: str = 'constant'
    delay_s: float = param(0.0, 's', 0.0, _MAX_DELAY_S)
    jitter: JitterConfig | None = None
    trace: TraceConfig | None = None
    loss: LossConfig = field(default_factory=LossConfig)
    reorder: bool = False
    seed: int = 1
    name: str = 'link'

    @classmethod
    def from_dict(
        cls, d: Mapping[str, Any] | None, name: str = 'link', base_dir: str | Path | None = None
    ) -> LinkConfig:
        """Validate a configuration mapping; errors name the key and its range."""
        d = _keys({} if d is None else d, cls, name)
        model = CHECKS.choice(d.get('model', 'constant'), f'{name}.model', LINK_MODELS)
        delay = CHECKS.declared(cls, d, 'delay_s', name, default=0.0)
        jitter = trace = None
        if model == 'jitter':
            if 'jitter' not in d:
                raise ParameterError(
                    f'{name}.jitter',
                    None,
                    '-',
                    "a mapping with 'distribution' (required for model jitter)",
                )
            jitter = JitterConfig.from_dict(d['jitter'], f'{name}.jitter')
        if model == 'trace':
            if 'trace' not in d:
                raise ParameterError(
                    f'{name}.trace',
                    None,
                    '-',
                    "a mapping with 'file' and 'format' (required for model trace)",
                )
            trace = TraceConfig.from_dict(d['trace'], f'{name}.trace', base_dir)
        loss = LossConfig.from_dict(d.get('loss') or {}, f'{name}.loss')
        seed = d.get('seed', 1)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ParameterError(f'{name}.seed', seed, '-', 'an integer >= 0')
        reorder = CHECKS.flag(d.get('reorder', False), f'{name}.reorder')
        return cls(model, delay, jitter, trace, loss, reorder, int(seed), name)

    def nominal_delay_s(self, trace_ns: np.ndarray | None = None) -> float:
        """Mean one-way delay [s] (ignoring the clipping at zero of the jitter)."""
        if self.model == 'constant':
            return self.delay_s
        if self.model == 'jitter':
            assert self.jitter is not None
            return max(0.0, self.delay_s + self.jitter.mean_s)
        if trace_ns is None:
            assert self.trace is not None
            trace_ns = load_trace(self.trace.file, self.trace.format, self.trace.unit)
        return float(np.mean(trace_ns)) * 1e-9


# --------------------------------------------------------------------------- kernels
@numba.njit(cache=True)
def _gilbert_elliott(u_trans, u_loss, p_gb, p_bg, loss_good, loss_bad, state, lost):
    """Run the Gilbert-Elliott chain over one block; returns the final state (1 = bad)."""
    for i in range(u_trans.size):
        if state == 0:
            if u_trans[i] < p_gb:
                state = 1
        else:
            if u_trans[i] < p_bg:
                state = 0
        p = loss_bad if state == 1 else loss_good
        lost[i] = u_loss[i] < p
    return state


@numba.njit(cache=True)
def usable_step(arrival_ns, dt_ns, t0_ns=0):
    """Receiver step from which each sample may be used (exchange rule).

    Sample ``j`` is usable at step ``k`` iff ``a_j <= t_{k-1} = t0 + (k-1)*dt``, so the
    first such step is ``ceil((a_j - t0)/dt) + 1`` (at least 0). Lost samples get
    ``int64 max``.

    Parameters
    ----------
    arrival_ns : numpy.ndarray
        Arrival times [ns], int64, :data:`LOST_NS` for lost.
    dt_ns : int
        Receiver step [ns].
    t0_ns : int
        Time of step 0 [ns].

    Returns
    -------
    numpy.ndarray
        int64 step indices.
    """
    out = np.empty(arrival_ns.size, np.int64)
    big = np.iinfo(np.int64).max
    for j in range(arrival_ns.size):
        a = arrival_ns[j]
        if a == big:
            out[j] = big
        else:
            q = a - t0_ns
            k = -((-q) // dt_ns) + 1
            out[j] = k if k > 0 else 0
    return out


@numba.njit(cache=True)
def newest_usable(arrival_ns, n_steps, dt_ns, t0_ns=0):
    """Index of the newest sample usable at each receiver step.

    For step ``k`` (``t_k = t0 + k*dt``): the largest ``j`` with
    ``arrival_ns[j] <= t_{k-1}``; ``-1`` while none has arrived (the receiver then
    holds its initial value). Samples are on the sender grid ``t_j = t0 + j*dt``.

    Parameters
    ----------
    arrival_ns : numpy.ndarray
        Arrival times [ns] from :meth:`Channel.schedule`, int64.
    n_steps : int
        Number of receiver steps.
    dt_ns : int
        Step [ns].
    t0_ns : int
        Time of step 0 [ns].

    Returns
    -------
    numpy.ndarray
        int64 array of shape ``(n_steps,)``.
    """
    out = np.full(n_steps, -1, np.int64)
    steps = usable_step(arrival_ns, dt_ns, t0_ns)
    for j in range(arrival_ns.size):
        k = steps[j]
        if k < n_steps and j > out[k]:
            out[k] = j
    for k in range(1, n_steps):
        if out[k - 1] > out[k]:
            out[k] = out[k - 1]
    return out


def delivery_order(arrival_ns: np.ndarray) -> np.ndarray:
    """Indices of the delivered samples sorted by arrival time (ties by index).

    The order in which the relay delivers samples; feed compensators in this order
    (with the order kept it is simply the delivered indices in increasing order).

    Returns
    -------
    numpy.ndarray
        int64 indices.
    """
    arrival_ns = np.asarray(arrival_ns, dtype=np.int64)
    idx = np.flatnonzero(arrival_ns != LOST_NS)
    return idx[np.argsort(arrival_ns[idx], kind='stable')].astype(np.int64)


# ------------------------------------------------------------------------- the core
class Channel:
    """One direction of the emulated link (both faces over one core).

    Parameters
    ----------
    config : LinkConfig
        Validated configuration.
    trace_ns : numpy.ndarray, optional
        One-way delays [ns] to replay (otherwise read from ``config.trace.file``).

    Notes
    -----
    A fresh channel's ``schedule(n, dt_ns, t0_ns)`` equals ``n`` calls
    ``send(t0_ns + j*dt_ns)`` (``LOST_NS`` where ``send`` returns ``None``); both
    continue from the channel's current position. :meth:`reset` restarts the streams.
    """

    def __init__(self, config: LinkConfig, trace_ns: np.ndarray | None = None) -> None:
        if not isinstance(config, LinkConfig):
            raise TypeError('config must be a LinkConfig (use LinkConfig.from_dict)')
        self.config = config
        self._trace: np.ndarray | None = None
        if config.model == 'trace':
            if trace_ns is None:
                assert config.trace is not None
                trace_ns = load_trace(config.trace.file, config.trace.format, config.trace.unit)
            self._trace = np.asarray(trace_ns, dtype=np.int64)
        self._delay_ns = int(round(config.delay_s * 1e9))
        self.reset()

    # -- state ---------------------------------------------------------------------
    def reset(self) -> None:
        """Restart the random streams and the order/loss state."""
        ss_delay, ss_loss = np.random.SeedSequence(self.config.seed).spawn(2)
        self._rng_delay = np.random.Generator(np.random.PCG64(ss_delay))
        self._rng_loss = np.random.Generator(np.random.PCG64(ss_loss))
        self._ge_state = 0
        self._block_delay = np.empty(0, np.int64)
        self._block_lost = np.empty(0, np.bool_)
        self._pos = 0
        self._n_drawn = 0
        self._last_arrival = np.iinfo(np.int64).min
        self.sent = 0
        self.lost = 0

    @property
    def trace_ns(self) -> np.ndarray | None:
        """Replayed one-way delays [ns] (model ``trace``)."""
        return self._trace

    def _draw_block(self) -> None:
        n = BLOCK_SIZE
        cfg = self.config
        if cfg.model == 'constant':
            delay = np.full(n, self._delay_ns, np.int64)
        elif cfg.model == 'jitter':
            assert cfg.jitter is not None
            d_s = cfg.delay_s + cfg.jitter.draw(self._rng_delay, n)
            delay = np.rint(np.maximum(d_s, 0.0) * 1e9).astype(np.int64)
        else:
            assert self._trace is not None
            j = self._n_drawn + np.arange(n)
            m = self._trace.size
            j = j % m if cfg.trace is not None and cfg.trace.loop else np.minimum(j, m - 1)
            delay = self._trace[j]
        loss = cfg.loss
        if loss.model == 'none':
            lost = np.zeros(n, np.bool_)
        elif loss.model == 'bernoulli':
            lost = self._rng_loss.random(n) < loss.rate
        else:
            u_trans = self._rng_loss.random(n)
            u_loss = self._rng_loss.random(n)
            lost = np.empty(n, np.bool_)
            self._ge_state = int(
                _gilbert_elliott(
                    u_trans,
                    u_loss,
                    loss.p_good_to_bad,
                    loss.p_bad_to_good,
                    loss.loss_in_good,
                    loss.loss_in_bad,
                    self._ge_state,
                    lost,
                )
            )
        self._block_delay = delay
        self._block_lost = lost
        self._pos = 0
        self._n_drawn += n

    def _take(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        delays, losts = [], []
        need = n
        while need > 0:
            if self._pos >= self._block_delay.size:
                self._draw_block()
            m = min(need, self._block_delay.size - self._pos)
            delays.append(self._block_delay[self._pos : self._pos + m])
            losts.append(self._block_lost[self._pos : self._pos + m])
            self._pos += m
            need -= m
        if not delays:
            return np.empty(0, np.int64), np.empty(0, np.bool_)
        return np.concatenate(delays), np.concatenate(losts)

    # -- event face ----------------------------------------------------------------
    def send(self, stamp_ns: int) -> int | None:
        """Emulate the transfer of one sample.

        Parameters
        ----------
        stamp_ns : int
            Sample time [ns] (the message's ``header.stamp``).

        Returns
        -------
        int or None
            Arrival time [ns], or ``None`` if the sample is lost.
        """
        if self._pos >= self._block_delay.size:
            self._draw_block()
        delay = int(self._block_delay[self._pos])
        lost = bool(self._block_lost[self._pos])
        self._pos += 1
        self.sent += 1
        if lost:
            self.lost += 1
            return None
        arrival = int(stamp_ns) + delay
        if not self.config.reorder and arrival < self._last_arrival:
            arrival = self._last_arrival
        self._last_arrival = max(self._last_arrival, arrival)
        return arrival

    # -- grid face -----------------------------------------------------------------
    def schedule(self, n_samples: int, dt_ns: int, t0_ns: int = 0) -> np.ndarray:
        """Arrival times of ``n_samples`` samples stamped ``t0_ns + j*dt_ns``.

        Parameters
        ----------
        n_samples : int
            Number of samples (one per sender step).
        dt_ns : int
            Sender step [ns], > 0.
        t0_ns : int
            Stamp of the first sample [ns].

        Returns
        -------
        numpy.ndarray
            int64 arrival times [ns], :data:`LOST_NS` for lost samples.
        """
        n = int(n_samples)
        if n < 0:
            raise ParameterError('n_samples', n_samples, '-', 'an integer >= 0')
        if int(dt_ns) <= 0:
            raise ParameterError('dt_ns', dt_ns, 'ns', 'an integer > 0')
        delay, lost = self._take(n)
        stamps = int(t0_ns) + np.arange(n, dtype=np.int64) * int(dt_ns)
        arrival = stamps + delay
        ok = ~lost
        if not self.config.reorder and ok.any():
            delivered = arrival[ok]
            start = np.int64(self._last_arrival)
            delivered = np.maximum.accumulate(np.concatenate(([start], delivered)))[1:]
            arrival[ok] = delivered
        if ok.any():
            self._last_arrival = max(self._last_arrival, int(arrival[ok].max()))
        arrival[lost] = LOST_NS
        self.sent += n
        self.lost += int(lost.sum())
        return arrival

    def delays_ns(self, n_samples: int) -> np.ndarray:
        """Draw the next ``n_samples`` raw delays [ns] (before order keeping; lost: -1)."""
        delay, lost = self._take(int(n_samples))
        out = delay.copy()
        out[lost] = -1
        self.sent += int(n_samples)
        self.lost += int(lost.sum())
        return out
