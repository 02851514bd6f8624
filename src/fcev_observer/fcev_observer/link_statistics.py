# SPDX-License-Identifier: Apache-2.0
"""Statistics of one direction of the link from its schedule (``fcev_msgs/LinkStatistics``).

The offline engine knows the whole arrival schedule of a direction
(:meth:`fcev_observer.link.Channel.schedule`); :func:`link_statistics` turns it into the
counters and delays that the delay relay reports on ``/link/statistics`` while it runs,
at any set of report times, without a loop over the samples.

Notes
-----
For sample ``j`` (stamp ``t_j = j dt``) with arrival ``a_j`` (:data:`~fcev_observer.link.
LOST_NS` if lost), at report time ``T``:

* received: samples sent by ``T``, ``min(n, floor(T / dt) + 1)``; lost: lost samples
  among them; delivered: samples with ``a_j <= T``;
* late: delivered samples that arrived after a sample with a higher sequence number,
  ``a_j > min_{i>j} a_i`` (the receiver drops them);
* gaps: sequence numbers missing below the newest delivered one;
* delays ``a_j - t_j`` [s]: last, mean, minimum and maximum over the samples delivered by
  ``T``, and the nearest-rank 99th percentile of those delivered since the previous
  report time.
"""

from __future__ import annotations

import numpy as np

from .link import LOST_NS, delivery_order

__all__ = ['DELAY_KEYS', 'link_statistics']

#: Delay statistics of :func:`link_statistics` [s].
DELAY_KEYS = ('delay_last', 'delay_mean', 'delay_min', 'delay_max', 'delay_p99')


def link_statistics(
    arrival_ns: np.ndarray, dt_ns: int, times_ns: np.ndarray
) -> dict[str, np.ndarray]:
    """Statistics of one direction of the link at given times.

    Parameters
    ----------
    arrival_ns : numpy.ndarray
        Arrival of sample ``j`` (stamp ``j * dt_ns``) [ns], ``LOST_NS`` if lost.
    dt_ns : int
        Sender step [ns].
    times_ns : numpy.ndarray
        Times of the statistics [ns], increasing.

    Returns
    -------
    dict of str to numpy.ndarray
        ``received``, ``delivered``, ``lost``, ``gaps``, ``late`` (int64) and the
        :data:`DELAY_KEYS` [s] (NaN while nothing has arrived), one value per time.
    """
    arrival = np.asarray(arrival_ns, dtype=np.int64)
    times = np.asarray(times_ns, dtype=np.int64)
    n = arrival.size
    lost_mask = arrival == LOST_NS
    order = delivery_order(arrival)
    arrived = arrival[order]
    delay_s = (arrived - order * np.int64(dt_ns)) * 1e-9
    count = np.searchsorted(arrived, times, side='right')
    received = np.minimum(n, times // dt_ns + 1)
    lost = np.concatenate(([0], np.cumsum(lost_mask)))[received]
    suffix_min = np.minimum.accumulate(np.where(lost_mask, LOST_NS, arrival)[::-1])[::-1]
    later_min = np.concatenate((suffix_min[1:], [LOST_NS]))
    late_mask = (~lost_mask[order]) & (arrived > later_min[order])
    late = np.concatenate(([0], np.cumsum(late_mask)))[count]
    newest = np.concatenate(([-1], np.maximum.accumulate(order)))[count]
    gaps = newest + 1 - count
    if order.size:
        stats = _delays(delay_s, arrived, count, times)
    else:
        stats = {key: np.full(times.size, np.nan) for key in DELAY_KEYS}
    return {
        'received': received.astype(np.int64),
        'delivered': count.astype(np.int64),
        'lost': lost.astype(np.int64),
        'gaps': gaps.astype(np.int64),
        'late': late.astype(np.int64),
        **stats,
    }


def _delays(
    delay_s: np.ndarray, arrived: np.ndarray, count: np.ndarray, times: np.ndarray
) -> dict[str, np.ndarray]:
    """Delay statistics of the samples delivered by each time (delivery order)."""
    cum = np.concatenate(([0.0], np.cumsum(delay_s)))
    low = np.concatenate(([np.nan], np.minimum.accumulate(delay_s)))
    high = np.concatenate(([np.nan], np.maximum.accumulate(delay_s)))
    last = np.concatenate(([np.nan], delay_s))
    with np.errstate(invalid='ignore', divide='ignore'):
        mean = np.where(count > 0, cum[count] / np.maximum(count, 1), np.nan)
    window = np.searchsorted(times, arrived, side='left')  # report time that first includes it
    valid = window < times.size
    sort = np.lexsort((delay_s[valid], window[valid]))
    w_sorted = window[valid][sort]
    d_sorted = delay_s[valid][sort]
    starts = np.searchsorted(w_sorted, np.arange(times.size), side='left')
    stops = np.searchsorted(w_sorted, np.arange(times.size), side='right')
    sizes = stops - starts
    rank = starts + np.ceil(0.99 * sizes).astype(np.int64) - 1
    picked = d_sorted[np.clip(rank, 0, max(d_sorted.size - 1, 0))] if d_sorted.size else np.nan
    p99 = np.where(sizes > 0, picked, np.nan)
    return {
        'delay_last': last[count],
        'delay_mean': mean,
        'delay_min': low[count],
        'delay_max': high[count],
        'delay_p99': p99,
    }
