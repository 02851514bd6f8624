# SPDX-License-Identifier: Apache-2.0
"""Directly coupled reference loop of the two sites ("0 ms" reference).

Both site kernels step in one compiled time loop with no link and no delay. The
exchange is the Jacobi scheme of ``docs/design.md`` ("Step and exchange semantics"):
at step ``k`` site 1 uses site 2's outputs of step ``k-1`` (vehicle speed, power
request) and site 2 uses site 1's outputs of step ``k-1`` (torque demand, source
power); before step 0 every received value is 0. This one-step lag is the
communication lag of every co-simulation at the step ``dt``; a link with zero
delay reproduces this loop exactly.

Notes
-----
The loop runs steps ``k = 0 .. n-1`` for a reference speed sampled at
``t_k = k dt``, ``k = 0 .. n`` (site 1 needs ``v_ref(t_{k+1})`` for its
feed-forward), and records the outputs ``y_k`` of both sites every
``record_every`` steps. The final states (after step ``n-1``, i.e. at
``t_n``) hold the cumulative integrals (distance, energies, hydrogen).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from fcev_bringup.errors import ParameterError
from fcev_site1.site import (
    SITE1_OUTPUTS,
    SITE1_STATE,
    Y1_SOURCE_POWER,
    Y1_TORQUE_DEMAND,
    site1_step,
)
from fcev_site2.site import (
    OUT_POWER_REQUEST,
    OUT_VEHICLE_SPEED,
    SITE2_OUTPUTS,
    SITE2_STATE,
    site2_step,
)

__all__ = ['DirectRun', 'run_direct', 'direct_loop', 'reference_on_grid']


@numba.njit(cache=True)
def direct_loop(p1, p2, state1, state2, v_ref, dt, record_every, rec1, rec2):
    """Step both sites over a reference-speed grid with the Jacobi exchange.

    Parameters
    ----------
    p1 : Site1Kernel
        Site-1 kernel parameters.
    p2 : Site2Kernel
        Site-2 kernel parameters.
    state1 : numpy.ndarray
        Site-1 state, shape ``(batch, NS1)``; advanced in place to ``t_n``.
    state2 : numpy.ndarray
        Site-2 state, shape ``(batch, NS2)``; advanced in place to ``t_n``.
    v_ref : numpy.ndarray
        Reference speed at ``t_k = k dt`` [m/s], shape ``(n + 1,)``.
    dt : float
        Step [s].
    record_every : int
        Record the outputs of every ``record_every``-th step.
    rec1 : numpy.ndarray
        Site-1 outputs, shape ``(n_rec, batch, NO1)`` with
        ``n_rec = ceil(n / record_every)``; written.
    rec2 : numpy.ndarray
        Site-2 outputs, shape ``(n_rec, batch, NO2)``; written.
    """
    batch = state1.shape[0]
    out1 = np.zeros((batch, rec1.shape[2]))
    out2 = np.zeros((batch, rec2.shape[2]))
    rx_speed = np.zeros(batch)  # site 1 receives from site 2
    rx_power_request = np.zeros(batch)
    rx_torque_demand = np.zeros(batch)  # site 2 receives from site 1
    rx_source_power = np.zeros(batch)
    v_now = np.empty(batch)
    v_next = np.empty(batch)
    r = 0
    for k in range(v_ref.shape[0] - 1):
        v_now[:] = v_ref[k]
        v_next[:] = v_ref[k + 1]
        site1_step(p1, state1, v_now, v_next, rx_speed, rx_power_request, dt, out1)
        site2_step(p2, state2, rx_torque_demand, rx_source_power, dt, out2)
        for b in range(batch):  # exchange at the step boundary
            rx_speed[b] = out2[b, OUT_VEHICLE_SPEED]
            rx_power_request[b] = out2[b, OUT_POWER_REQUEST]
            rx_torque_demand[b] = out1[b, Y1_TORQUE_DEMAND]
            rx_source_power[b] = out1[b, Y1_SOURCE_POWER]
        if k % record_every == 0:
            rec1[r] = out1
            rec2[r] = out2
            r += 1


@dataclass(frozen=True)
class DirectRun:
    """Recorded result of :func:`run_direct`.

    Attributes
    ----------
    time_s : numpy.ndarray
        Sample times ``t_k`` of the records [s], shape ``(n_rec,)``.
    site1 : numpy.ndarray
        Site-1 outputs, shape ``(n_rec, batch, NO1)``, columns :attr:`site1_names`.
    site2 : numpy.ndarray
        Site-2 outputs, shape ``(n_rec, batch, NO2)``, columns :attr:`site2_names`.
    site1_state : numpy.ndarray
        Site-1 state at the end ``t_n``, shape ``(batch, NS1)``.
    site2_state : numpy.ndarray
        Site-2 state at the end ``t_n``, shape ``(batch, NS2)``.
    v_ref : numpy.ndarray
        Reference speed on the step grid ``t_k = k dt``, ``k = 0..n`` [m/s].
    dt_s : float
        Step [s].
    record_every : int
        Steps between records.
    """

    time_s: np.ndarray
    site1: np.ndarray
    site2: np.ndarray
    site1_state: np.ndarray
    site2_state: np.ndarray
    v_ref: np.ndarray
    dt_s: float
    record_every: int
    site1_names: tuple[str, ...] = SITE1_OUTPUTS
    site2_names: tuple[str, ...] = SITE2_OUTPUTS

    @property
    def duration_s(self) -> float:
        """Simulated time ``n dt`` [s]."""
        return (self.v_ref.shape[0] - 1) * self.dt_s

    def signal(self, name: str) -> np.ndarray:
        """Recorded output by name, shape ``(n_rec, batch)``.

        Parameters
        ----------
        name : str
            ``site1.<output>``, ``site2.<output>``, or a bare output name that only
            one site has.
        """
        site, _, bare = name.rpartition('.')
        hits = []
        if site in ('', 'site1') and bare in self.site1_names:
            hits.append(self.site1[:, :, self.site1_names.index(bare)])
        if site in ('', 'site2') and bare in self.site2_names:
            hits.append(self.site2[:, :, self.site2_names.index(bare)])
        if len(hits) != 1:
            why = 'is in both sites, prefix it with site1. or site2.' if hits else 'is no output'
            known = [f'site1.{n}' for n in self.site1_names] + [
                f'site2.{n}' for n in self.site2_names
            ]
            raise KeyError(f'{name!r} {why}; outputs: {", ".join(known)}') from None
        return hits[0]

    def final(self, name: str) -> np.ndarray:
        """Final state column by name (``site1.<state>`` or ``site2.<state>``).

        Shape ``(batch,)``.
        """
        site, _, bare = name.partition('.')
        names, state = {
            'site1': (SITE1_STATE, self.site1_state),
            'site2': (SITE2_STATE, self.site2_state),
        }.get(site, ((), None))
        if bare not in names:
            known = [f'site1.{n}' for n in SITE1_STATE] + [f'site2.{n}' for n in SITE2_STATE]
            raise KeyError(f'{name!r} is no state; states: {", ".join(known)}') from None
        return state[:, names.index(bare)]


def reference_on_grid(cycle: Any, dt_s: float) -> np.ndarray:
    """Reference speed of a drive cycle on the step grid ``t_k = k dt`` [m/s].

    Parameters
    ----------
    cycle : fcev_site1.cycle.DriveCycle or array_like
        A drive cycle (its ``on_grid(dt_s)`` gives ``(t_s, v_mps)``), or the speeds
        [m/s] already on the grid.
    dt_s : float
        Step [s].
    """
    if hasattr(cycle, 'on_grid'):
        _, grid = cycle.on_grid(dt_s)
    else:
        grid = cycle
    v_ref = np.ascontiguousarray(grid, dtype=np.float64)
    if v_ref.ndim != 1 or v_ref.shape[0] < 2 or not np.isfinite(v_ref).all() or (v_ref < 0).any():
        raise ParameterError(
            'cycle',
            f'array of shape {v_ref.shape}',
            'm/s',
            'a 1-D array of at least 2 finite speeds >= 0',
        )
    return v_ref


def run_direct(
    site1_params: Any,
    site2_params: Any,
    cycle: Any,
    dt_s: float = 0.01,
    batch: int = 1,
    record_every: int | None = None,
) -> DirectRun:
    """Run the directly coupled sites over a drive cycle (the "0 ms" reference).

    Parameters
    ----------
    site1_params : fcev_site1.site.Site1Params
        Site-1 parameters.
    site2_params : fcev_site2.params.Site2Params
        Site-2 parameters.
    cycle : drive cycle or array_like
        See :func:`reference_on_grid`.
    dt_s : float
        Step [s], default 0.01.
    batch : int
        Number of identical runs stepped at once (for throughput), default 1.
    record_every : int or None
        Steps between records; ``None`` records every 0.1 s (``round(0.1 / dt_s)``,
        at least 1), the default recording period of ``docs/design.md``.

    Returns
    -------
    DirectRun
        Recorded outputs of both sites and the final states.
    """
    if not (isinstance(dt_s, (int, float)) and np.isfinite(dt_s) and 0.0 < dt_s <= 1.0):
        raise ParameterError('dt_s', dt_s, 's', 'a number in (0, 1]')
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ParameterError('batch', batch, '-', 'an integer >= 1')
    if record_every is None:
        record_every = max(1, round(0.1 / dt_s))
    if (
        isinstance(record_every, bool)
        or not isinstance(record_every, (int, np.integer))
        or record_every < 1
    ):
        raise ParameterError('record_every', record_every, '-', 'an integer >= 1')
    v_ref = reference_on_grid(cycle, float(dt_s))
    n_steps = v_ref.shape[0] - 1
    n_rec = -(-n_steps // record_every)
    state1 = site1_params.initial_state(int(batch))
    state2 = site2_params.initial_state(int(batch))
    rec1 = np.zeros((n_rec, int(batch), len(SITE1_OUTPUTS)))
    rec2 = np.zeros((n_rec, int(batch), len(SITE2_OUTPUTS)))
    direct_loop(
        site1_params.kernel(),
        site2_params.kernel(),
        state1,
        state2,
        v_ref,
        float(dt_s),
        int(record_every),
        rec1,
        rec2,
    )
    return DirectRun(
        time_s=np.arange(n_rec) * record_every * float(dt_s),
        site1=rec1,
        site2=rec2,
        site1_state=state1,
        site2_state=state2,
        v_ref=v_ref,
        dt_s=float(dt_s),
        record_every=int(record_every),
    )
