# SPDX-License-Identifier: Apache-2.0
"""Replay a measured two-host link in the offline engine.

A run on two hosts (:mod:`fcev_bringup.twohost`) does not see the configured delay
exactly: the link adds a few ms of jitter, and each node adds its own lateness (a paced
step that runs late, an executor that takes a message late). This module turns the bag
of such a run into one one-way delay trace per direction (the engine's link model
``trace``) that reproduces *when each coupling sample became usable at the receiving
site*, so that the engine run with these traces is the like-for-like reference of the
two-host run.

Notes
-----
Engine (:mod:`fcev_bringup.engine`, :func:`fcev_observer.link.usable_step`): sample ``j``
(stamp ``t_j = t_0 + j dt``) with arrival ``a_j = t_j + d_j`` is handed to the observer
after the first step ``m`` with ``t_m >= a_j``; the estimate made then is for
``t_{m+1}`` and the site uses it at step ``m + 1``. Sample ``j`` is therefore first used
at step ``K`` iff ``t_{K-2} < a_j <= t_{K-1}``.

Live graph (paced, wall clock): the observer feeds a sample when it arrives (the
measured delay is the arrival on the observer's clock minus the stamp) and publishes, at
its step ``m``, the estimate stamped ``t_{m+1}``; the site takes at its step ``k`` the
estimate stamped ``t_k``, or the newest older one if that has not arrived
(docs/design.md, "Step hand-off in paced mode"). So sample ``j`` first reaches the site
at the first site step whose consumed estimate was made after ``j`` arrived:

1. ``q_j``: the first estimate (by ``seq``) published at or after the arrival ``A_j``
   (both are the log times of the receiving host's recorder);
2. ``s_k``: the estimate the site consumed at its step ``k``, found by value: site 1's
   ``/site1/driver/state.feedback_speed`` is the vehicle speed it used, site 2's
   ``/site2/motor/state.supply_power`` the source power (:data:`CONSUMED`); among equal
   values (car at rest) the ``seq`` nearest ``k`` that keeps ``s`` non-decreasing;
3. ``K_j``: the first step with ``s_k >= q_j``.

The replayed arrival is the measured one moved into the engine's window of that step,
``a_j = clip(A_j, t_{K_j-2} + 1 ns, t_{K_j-1})`` (kept in order), and the trace is
``d_j = max(a_j - t_j, 0)``. A step that ran late, or an estimate the site took late
(measured: tens of steps behind on a loaded 2-core machine), delays the use of the
samples, and the trace says so; where nothing was late the measured delay stays as it
was (the observer's delay measurement and an adaptive gain see the same values).

What a trace cannot hold: a safe state (the engine has none: compare runs that stayed
``running``); nor, before the step hand-off, a site that consumed the estimate for
``t_{k+1}`` at step ``k`` (its observer stepped first; about half of the steps with both
nodes woken at ``t_k``), which got the samples one step earlier in the replay. Measured
before the hand-off, sliding observers at 250 ms: 300 s on a quiet machine, the
replayed run's p_n lie 0.004-0.007 from the two-host ones (nominal delay 0.02-0.03),
energies within 0.3 %; 60 s at a load average of 7, p_n 0.002-0.014 (nominal 0.08-0.19),
hydrogen 2.2 % (nominal 4.8 %), where the ECU's switch to the minimum fuel-cell power
while the estimated power request is negative makes a step's difference last seconds;
60 s at 16, p_n 0.05-0.15 (nominal 0.8-1.9), hydrogen 2.7 % (nominal 5.1 %).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader

from fcev_common.contract import DIRECTION_NAMES, STATES, received_by, site_topics

from .bagwriter import fcev_typestore
from .errors import ParameterError

__all__ = [
    'CONSUMED',
    'consumed_estimates',
    'estimate_lag_s',
    'first_use_steps',
    'measured_delays',
    'replay_delays',
    'replay_experiment',
    'trace_link',
]

#: Receiving site -> (state topic, its field holding the consumed input, the estimate's
#: field of the same value).
CONSUMED: Mapping[str, tuple[str, str, str]] = {
    'site1': (STATES.driver, 'feedback_speed', 'vehicle_speed'),
    'site2': (STATES.motor, 'supply_power', 'source_power'),
}
NS = 1_000_000_000


def _ints(values: Any, name: str) -> np.ndarray:
    out = np.asarray(values, dtype=np.int64)
    if out.ndim != 1:
        raise ParameterError(name, out.shape, '-', 'a one-dimensional array')
    return out


def consumed_estimates(
    estimate_seq: np.ndarray,
    estimate_values: np.ndarray,
    step_k: np.ndarray,
    consumed_values: np.ndarray,
) -> np.ndarray:
    """``seq`` of the estimate each site step consumed, found by value.

    Parameters
    ----------
    estimate_seq : numpy.ndarray
        ``seq`` of the estimates (the step they are for), increasing.
    estimate_values : numpy.ndarray
        One field of the estimates [signal unit].
    step_k : numpy.ndarray
        Site steps with a record of the consumed input, increasing.
    consumed_values : numpy.ndarray
        The input the site used at those steps [signal unit].

    Returns
    -------
    numpy.ndarray
        int64, one per step: the matching ``seq`` nearest ``k`` among those not older
        than the previous step's and at most ``k + 2``; where none matches (before the
        first estimate, or a step that used no estimate) the previous one (0 at first).
    """
    seq = _ints(estimate_seq, 'estimate_seq')
    values = np.asarray(estimate_values, dtype=float)
    steps = _ints(step_k, 'step_k')
    used = np.asarray(consumed_values, dtype=float)
    if values.shape != seq.shape or used.shape != steps.shape:
        raise ParameterError(
            'estimate_values/consumed_values',
            (values.shape, used.shape),
            '-',
            'the shapes of estimate_seq and step_k',
        )
    if np.any(np.diff(seq) <= 0):
        raise ParameterError('estimate_seq', 'not increasing', '-', 'increasing')
    out = np.zeros(steps.size, np.int64)
    prev, lo = 0, 0
    for i, k in enumerate(steps):
        hi = int(np.searchsorted(seq, k + 2, side='right'))
        cand = np.flatnonzero(values[lo:hi] == used[i]) + lo
        if cand.size:
            best = int(cand[np.argmin(np.abs(seq[cand] - k))])
            prev, lo = int(seq[best]), best
        out[i] = prev
    return out


def first_use_steps(
    arrival_ns: np.ndarray,
    estimate_seq: np.ndarray,
    estimate_log_ns: np.ndarray,
    step_k: np.ndarray,
    consumed_seq: np.ndarray,
) -> np.ndarray:
    """Site step at which each received sample was first used (``K_j``, module notes).

    Parameters
    ----------
    arrival_ns : numpy.ndarray
        Arrival of the samples at the receiving host [ns].
    estimate_seq, estimate_log_ns : numpy.ndarray
        ``seq`` of the receiving observer's estimates and their log times on the same
        host [ns].
    step_k, consumed_seq : numpy.ndarray
        Site steps and the estimate each consumed (:func:`consumed_estimates`).

    Returns
    -------
    numpy.ndarray
        int64 step per sample; ``step_k[-1] + 1`` for a sample no recorded step used.
    """
    arrival = _ints(arrival_ns, 'arrival_ns')
    seq = _ints(estimate_seq, 'estimate_seq')
    published = np.maximum.accumulate(_ints(estimate_log_ns, 'estimate_log_ns'))
    steps = _ints(step_k, 'step_k')
    used = np.maximum.accumulate(_ints(consumed_seq, 'consumed_seq'))
    if published.shape != seq.shape or used.shape != steps.shape or steps.size == 0:
        raise ParameterError(
            'estimate_log_ns/consumed_seq',
            (published.shape, used.shape),
            '-',
            'the (non-empty) shapes of estimate_seq and step_k',
        )
    steps, used = _every_step(steps, used)
    i = np.searchsorted(published, arrival, side='left')
    first_seq = np.where(i < seq.size, seq[np.minimum(i, seq.size - 1)], seq[-1] + 1)
    at = np.searchsorted(used, first_seq, side='left')
    return np.where(at < steps.size, steps[np.minimum(at, steps.size - 1)], steps[-1] + 1)


def _every_step(step_k: np.ndarray, consumed_seq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The consumed ``seq`` at every step from the first recorded one to the last: between
    two records (states on a coarser grid than the step), the lag ``k - s_k`` of the
    record before, kept within the next record's ``seq``."""
    if np.all(np.diff(step_k) == 1):
        return step_k, consumed_seq
    k = np.arange(step_k[0], step_k[-1] + 1, dtype=np.int64)
    before = np.searchsorted(step_k, k, side='right') - 1
    after = np.minimum(before + 1, step_k.size - 1)
    held = np.minimum(k - step_k[before] + consumed_seq[before], consumed_seq[after])
    return k, np.maximum.accumulate(held)


def replay_delays(
    stamp_ns: np.ndarray, arrival_ns: np.ndarray, first_step: np.ndarray, t0_ns: int, dt_ns: int
) -> np.ndarray:
    """One-way delays [ns] under which the engine first uses sample ``j`` at ``first_step[j]``.

    ``a_j = clip(arrival_j, t_{K-2} + 1, t_{K-1})`` kept non-decreasing, ``d_j = max(a_j -
    stamp_j, 0)`` (module notes); times relative to step 0 at ``t0_ns``.
    """
    stamp = _ints(stamp_ns, 'stamp_ns') - int(t0_ns)
    arrival = _ints(arrival_ns, 'arrival_ns') - int(t0_ns)
    k = _ints(first_step, 'first_step')
    if not (stamp.shape == arrival.shape == k.shape):
        raise ParameterError(
            'stamp_ns/arrival_ns/first_step',
            (stamp.shape, arrival.shape, k.shape),
            '-',
            'three arrays of one shape',
        )
    if int(dt_ns) <= 0:
        raise ParameterError('dt_ns', dt_ns, 'ns', 'an integer > 0')
    a = np.clip(arrival, (k - 2) * int(dt_ns) + 1, (k - 1) * int(dt_ns))
    a = np.maximum.accumulate(a) if a.size else a
    return np.maximum(a - stamp, 0)


def _read(bag: Path, topics: set[str]) -> dict[str, list]:
    data: dict[str, list] = {topic: [] for topic in topics}
    with AnyReader([Path(bag)], default_typestore=fcev_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, log_time, raw in reader.messages(connections=conns):
            data[conn.topic].append((log_time, reader.deserialize(raw, conn.msgtype)))
    missing = sorted(t for t, msgs in data.items() if not msgs)
    if missing:
        raise ParameterError('bag', str(bag), '-', f'a two-host bag with {", ".join(missing)}')
    return data


def _stamp(msg: Any) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def measured_delays(bag: str | os.PathLike[str], step_s: float) -> dict[str, np.ndarray]:
    """Replayed one-way delays [ns] per direction from the merged bag of a two-host run.

    Parameters
    ----------
    bag : path-like
        Bag in the standard layout (:func:`fcev_bringup.twohost.merge_site_bags`): each
        receiving site's ``…/coupling/in`` (log time = arrival), ``…/coupling/estimate``
        and the state topic of :data:`CONSUMED`, recorded on its own host at every step.
    step_s : float
        Step of the run [s].

    Returns
    -------
    dict
        ``{direction: int64 delays [ns]}``, one per sample from ``seq`` 0.

    Raises
    ------
    ParameterError
        A topic is missing, or the received samples are not every ``seq`` from 0 in
        order (a lost sample has no arrival to replay).
    """
    out = {}
    for site, dt_ns, (stamp, arrival, est_seq, est_log, step_k, used) in _site_records(bag, step_s):
        first = first_use_steps(arrival, est_seq, est_log, step_k, used)
        out[received_by(site).name] = replay_delays(stamp, arrival, first, stamp[0], dt_ns)
    return out


def estimate_lag_s(bag: str | os.PathLike[str], step_s: float) -> dict[str, float]:
    """Largest lag of the estimate each site consumed behind its step [s], per site.

    ``max_k (k - s_k) dt`` (module notes, item 2): 0 or ``dt`` when the site took the
    estimate for its step; a busy executor that takes the estimates late shows here.
    The replay turns such a lag into a later use of the samples, which an observer
    fed late predicts differently from one fed on time whose estimates are taken late;
    a lag of seconds (measured at a load average of 13) makes the replay no reference.
    """
    out = {}
    for site, dt_ns, (_, _, _, _, step_k, used) in _site_records(bag, step_s):
        out[site] = float(np.max(step_k - used)) * dt_ns / NS
    return out


def _site_records(
    bag: str | os.PathLike[str], step_s: float
) -> Iterator[tuple[str, int, tuple[np.ndarray, ...]]]:
    """``(site, step [ns], its :func:`_records`)`` for each site of :data:`CONSUMED`."""
    dt_ns = round(float(step_s) * NS)
    if dt_ns <= 0:
        raise ParameterError('step_s', step_s, 's', 'a number > 0')
    data = _read(Path(bag), _topics())
    for site in CONSUMED:
        yield site, dt_ns, _records(data, site, dt_ns)


def _topics() -> set[str]:
    topics = set()
    for site, (state, _, _) in CONSUMED.items():
        topics |= {site_topics(site).incoming, site_topics(site).estimate, state}
    return topics


def _records(data: Mapping[str, list], site: str, dt_ns: int) -> tuple[np.ndarray, ...]:
    """Stamps and arrivals of the samples ``site`` received, its observer's estimate
    ``seq`` and log times, its recorded steps and the estimate consumed at each."""
    state, field, estimate_field = CONSUMED[site]
    topics_of = site_topics(site)
    received = data[topics_of.incoming]
    seq = np.array([m.seq for _, m in received], np.int64)
    if not np.array_equal(seq, np.arange(seq.size)):
        raise ParameterError(
            f'bag {topics_of.incoming}',
            'samples missing or out of order',
            '-',
            'every seq from 0 in order',
        )
    stamp = np.array([_stamp(m) for _, m in received], np.int64)
    estimates = sorted(data[topics_of.estimate], key=lambda e: e[1].seq)
    est_seq = np.array([m.seq for _, m in estimates], np.int64)
    states = data[state]
    step_k = np.array([(_stamp(m) - stamp[0]) // dt_ns for _, m in states], np.int64)
    used = consumed_estimates(
        est_seq,
        np.array([getattr(m, estimate_field) for _, m in estimates]),
        step_k,
        np.array([getattr(m, field) for _, m in states]),
    )
    arrival = np.array([t for t, _ in received], np.int64)
    est_log = np.array([t for t, _ in estimates], np.int64)
    return stamp, arrival, est_seq, est_log, step_k, used


def trace_link(
    delays_ns: Mapping[str, np.ndarray], directory: str | os.PathLike[str]
) -> dict[str, dict[str, Any]]:
    """Write the traces (``<direction>.txt``, format ``one_way``, seconds) and return the
    experiment's ``link`` section that replays them (``loop: false``: the last delay holds).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    link = {}
    for name in DIRECTION_NAMES:
        path = directory / f'{name}.txt'
        values = np.asarray(delays_ns[name], dtype=np.int64)
        path.write_text(''.join(f'{d / NS:.9f}\n' for d in values.tolist()))
        link[name] = {
            'model': 'trace',
            'trace': {'file': str(path), 'format': 'one_way', 'unit': 's', 'loop': False},
        }
    return link


def replay_experiment(
    experiment: Any, run: Any, bag: str | os.PathLike[str], directory: str | os.PathLike[str]
) -> Any:
    """``experiment`` with the single run ``run`` on the replayed link of ``bag``.

    The run keeps its id, seed and compensator; its links become the traces of
    :func:`measured_delays` (written to ``directory``). ``fcev_bringup.engine.simulate``
    of the result is the reference of the two-host run, e.g.::

        replayed = simulate(replay_experiment(experiment, run, result.bag, out / 'link'))
    """
    from fcev_observer.link import LinkConfig  # noqa: PLC0415 -- cold start: numba kernels

    section = trace_link(measured_delays(bag, experiment.step_s), directory)
    links = {d: LinkConfig.from_dict(section[d], name=f'link.{d}') for d in DIRECTION_NAMES}
    return dataclasses.replace(experiment, runs=(dataclasses.replace(run, links=links),))
