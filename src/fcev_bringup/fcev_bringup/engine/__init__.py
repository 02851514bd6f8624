# SPDX-License-Identifier: Apache-2.0
"""Offline co-simulation engine: both sites, the link and the compensators in one loop.

The engine couples the site-1 kernel (driver, ECU, fuel cell, battery), the link of each
direction (:mod:`fcev_observer.link`, grid face), one compensator per received signal at
each receiving side (:mod:`fcev_observer.compensators`) and the site-2 kernel (motors,
vehicle) at a fixed step, for a batch of runs that share the model parameters, the cycle
and the step. The whole time loop is one ``numba.njit`` function
(:func:`~fcev_bringup.engine.loop.engine_loop`) that calls the kernels; runs differ by
link (delay, jitter, loss, seed) and compensator.

Modules: :mod:`~fcev_bringup.engine.loop` (the compiled loop and its buffers),
:mod:`~fcev_bringup.engine.simulate` (batch set-up, :class:`EngineResult`, the physics
checks), :mod:`~fcev_bringup.engine.bags` (the bag of a run),
:mod:`~fcev_bringup.engine.runner` (experiments, worker processes, progress) and
:mod:`~fcev_bringup.engine.manifest` (``manifest.json``). The names below are the
package's public interface.

Notes
-----
Step and exchange semantics (``docs/design.md``), for step ``k`` at ``t_k = k dt``:

1. site 1 reads its inputs ``u1_k`` = the estimates of the vehicle speed and the power
   request for ``t_k`` (made at step ``k-1``), computes ``y1_k`` and integrates; site 2
   likewise with the estimates of the torque demand and the source power. Both publish
   their coupling sample stamped ``t_k`` with ``seq = k``.
2. The link of each direction gives sample ``j`` its arrival time ``a_j`` (or loses it).
3. After the step, each compensator receives the samples with ``a_j <= t_k`` (in
   delivery order) and produces the estimate for ``t_{k+1}``, used at step ``k+1``.
   Compensator ``none`` is the zero-order hold of the newest arrived sample, so with no
   delay the sites see each other's outputs of step ``k-1``: the directly coupled loop
   (:mod:`fcev_bringup.direct`) exactly.
4. Before step 0 every received value is 0.

Model-based compensator: each receiving side runs a local copy of the *remote* site's
kernel driven by its own, undelayed outputs, which is what the remote site would compute
with an ideal link, and the observer adds the delayed residual ``x_d(t_s) - x_model(t_s)``
(:func:`fcev_observer.compensators.compensator_estimate`). The copies and their timing
are those of the observer node (:mod:`fcev_observer.model_copy`).

Full-resolution integrals for the physics checks are accumulated in the loop
(:data:`TOTALS`); :func:`balance_errors` evaluates the bus energy balance, the wheel
(work) balance and Faraday's law of every run.
"""

from __future__ import annotations

from .bags import BAG_TOPICS, write_bag
from .loop import COMPENSATED_SIGNALS, COMPENSATOR_STATUS, TOTALS, engine_loop
from .manifest import (
    manifest_entry,
    read_manifest,
    run_summary,
    summary_rows,
    write_manifest,
)
from .runner import EVENTS, Progress, run_experiment
from .simulate import EngineResult, balance_errors, reference_speed, simulate

__all__ = [
    'BAG_TOPICS',
    'COMPENSATED_SIGNALS',
    'COMPENSATOR_STATUS',
    'EVENTS',
    'TOTALS',
    'EngineResult',
    'Progress',
    'balance_errors',
    'engine_loop',
    'manifest_entry',
    'read_manifest',
    'reference_speed',
    'run_experiment',
    'run_summary',
    'simulate',
    'summary_rows',
    'write_bag',
    'write_manifest',
]
