# SPDX-License-Identifier: Apache-2.0
"""Local copies of the remote site's kernel for the model-based compensator.

Compensator ``model_based`` (:mod:`fcev_observer.compensators`) corrects a local model of
the remote site by the delayed residual. This module runs that model, for the observer
node (one copy, :class:`ModelCopy`) and for the offline engine (a batch of copies,
:class:`CopyBuffers` with :func:`advance_site2_copy` and :func:`advance_site1_copy`), with
the same kernels and the same timing:

* at site 1 a copy of the site-2 kernel (motors and vehicle), driven by site 1's own
  torque demand and source power, predicts the vehicle speed and the power request;
* at site 2 a copy of the site-1 kernel (driver, ECU, fuel cell, battery), driven by the
  drive cycle (known to both sites) and site 2's own vehicle speed and power request,
  predicts the torque demand and the source power.

Notes
-----
A copy is advanced once with zero inputs before step 0 ("step -1"), which gives its
state at ``t_1``. At step ``k`` it has been advanced with the inputs of step ``k-1``;
stepping it with the local outputs ``y_k`` gives its outputs for ``t_{k+1}``, the time
the estimate is for. The copy of site 1 reads ``v_ref(t_{k+1})`` and ``v_ref(t_{k+2})``
from the reference speed extended by its last value (indices held at the end of the
segment).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numpy as np

from fcev_common.contract import DIRECTIONS
from fcev_site1.site import NO1, Y1_SOURCE_POWER, Y1_TORQUE_DEMAND, site1_step
from fcev_site2.site import NO2, OUT_POWER_REQUEST, OUT_VEHICLE_SPEED, site2_step

__all__ = [
    'PREDICTED',
    'CopyBuffers',
    'ModelCopy',
    'advance_site1_copy',
    'advance_site2_copy',
    'copy_buffers',
    'extended_reference',
]

#: Receiving site -> output columns of its copy of the remote kernel that predict the
#: received signals, in message order (site 1 receives vehicle speed and power request).
PREDICTED: dict[str, tuple[int, int]] = {
    'site1': (OUT_VEHICLE_SPEED, OUT_POWER_REQUEST),
    'site2': (Y1_TORQUE_DEMAND, Y1_SOURCE_POWER),
}
_REMOTE = {d.receiver: d.sender for d in DIRECTIONS}


class CopyBuffers(NamedTuple):
    """State, outputs and inputs of ``M`` copies of one site's kernel.

    Attributes
    ----------
    state : numpy.ndarray
        Kernel state ``(M, NS)`` of the copied site; advanced in place.
    out : numpy.ndarray
        Outputs of the last advance ``(M, NO)``.
    u1, u2 : numpy.ndarray
        The local outputs that drive the copies ``(M,)``: torque demand [N m] and source
        power [W] for copies of site 2, vehicle speed [m/s] and power request [W] for
        copies of site 1.
    v_now, v_next : numpy.ndarray
        Work space ``(M,)``: reference speed at ``t_{k+1}`` and ``t_{k+2}`` [m/s] (copies
        of site 1).
    """

    state: np.ndarray
    out: np.ndarray
    u1: np.ndarray
    u2: np.ndarray
    v_now: np.ndarray
    v_next: np.ndarray


def copy_buffers(site: str, remote_params: Any, m: int) -> CopyBuffers:
    """Buffers of ``m`` copies at a receiving ``site`` (``m = 0`` allowed), at rest.

    Parameters
    ----------
    site : str
        Receiving site: ``site1`` (copies of site 2) or ``site2`` (copies of site 1).
    remote_params : Site2Params or Site1Params
        Parameters of the copied (remote) site.
    m : int
        Number of copies.
    """
    if site not in _REMOTE:
        msg = f'site = {site!r}: must be one of {sorted(_REMOTE)} [-]'
        raise ValueError(msg)
    n_out = NO2 if site == 'site1' else NO1
    return CopyBuffers(
        state=remote_params.initial_state(max(1, m))[:m].copy(),
        out=np.zeros((m, n_out)),
        u1=np.zeros(m),
        u2=np.zeros(m),
        v_now=np.zeros(m),
        v_next=np.zeros(m),
    )


def extended_reference(v_grid: np.ndarray) -> np.ndarray:
    """Reference speed ``v_ref(t_0 .. t_n)`` extended by its last value (``t_{n+1}``) [m/s]."""
    v = np.asarray(v_grid, dtype=np.float64)
    return np.concatenate((v, v[-1:]))


@numba.njit(cache=True)
def advance_site2_copy(p2, c, dt):
    """Step copies of site 2 (at site 1) with their inputs ``u1``, ``u2``; outputs in ``c.out``."""
    site2_step(p2, c.state, c.u1, c.u2, dt, c.out)


@numba.njit(cache=True)
def advance_site1_copy(p1, c, v_ref, k, dt):
    """Step copies of site 1 (at site 2) at step ``k`` with their inputs ``u1``, ``u2``.

    ``v_ref`` is the extended reference speed (:func:`extended_reference`), ``n + 2``
    values for ``n`` steps; the copies read ``v_ref(t_{k+1})`` and ``v_ref(t_{k+2})``.
    """
    i = min(k + 1, v_ref.shape[0] - 2)
    for m in range(c.state.shape[0]):
        c.v_now[m] = v_ref[i]
        c.v_next[m] = v_ref[i + 1]
    site1_step(p1, c.state, c.v_now, c.v_next, c.u1, c.u2, dt, c.out)


class ModelCopy:
    """The copy of the remote site's kernel at one receiving site (a batch of one).

    Parameters
    ----------
    site : str
        Receiving site: ``site1`` (a copy of site 2) or ``site2`` (a copy of site 1).
    remote_params : Site2Params or Site1Params
        Parameters of the copied site.
    dt_s : float
        Step [s].
    v_grid : numpy.ndarray, optional
        Reference speed on the step grid (``fcev_site1.cycle.reference_speed``) [m/s];
        needed by a copy of site 1.
    """

    def __init__(
        self, site: str, remote_params: Any, dt_s: float, v_grid: np.ndarray | None = None
    ) -> None:
        if site == 'site2' and v_grid is None:
            msg = 'v_grid = None: a copy of site 1 needs the reference speed [m/s]'
            raise ValueError(msg)
        self.site = site  # copy_buffers checks the name
        self._dt = float(dt_s)
        self._kernel = remote_params.kernel()
        self._buffers = copy_buffers(site, remote_params, 1)
        self._v_ref = None if v_grid is None else extended_reference(v_grid)
        self._cols = PREDICTED[site]
        self.advance(-1, 0.0, 0.0)  # state at t_1 after the zero inputs of "step -1"

    def advance(self, k: int, u1: float, u2: float) -> tuple[float, float]:
        """Step the copy with this site's outputs of step ``k``; its outputs for ``t_{k+1}``.

        Parameters
        ----------
        k : int
            Step of the local outputs (``-1`` for the start).
        u1, u2 : float
            This site's coupling outputs: torque demand [N m] and source power [W] at
            site 1, vehicle speed [m/s] and power request [W] at site 2.

        Returns
        -------
        tuple of float
            The predicted received signals for ``t_{k+1}`` (:data:`PREDICTED`).
        """
        c = self._buffers
        c.u1[0], c.u2[0] = u1, u2
        if self.site == 'site1':
            advance_site2_copy(self._kernel, c, self._dt)
        else:
            advance_site1_copy(self._kernel, c, self._v_ref, k, self._dt)
        return float(c.out[0, self._cols[0]]), float(c.out[0, self._cols[1]])
