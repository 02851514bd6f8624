# SPDX-License-Identifier: Apache-2.0
"""Benchmark of the model kernels and the directly coupled loop.

Usage::

    python bench/models.py            # default: 60 s of steps per kernel, full WLTC loop

Prints microseconds per step for one run (batch 1) and for 16 runs stepped at once
(batch 16, also per run), for ``site1_step``, ``site2_step`` and the full direct loop
over WLTC class 3b at 10 ms, and the ratio of the per-run cost at batch 16 to the
single-run baseline measured in the same invocation (< 1: batching pays). The kernels
run inside compiled loops, as in the offline engine; the Python-call cost of one
``site2_step`` (as a ROS node pays it) is printed for reference. Compilation is done
(or loaded from the numba cache) before timing.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]
for _pkg in ('fcev_site1', 'fcev_site2', 'fcev_bringup'):
    sys.path.insert(0, str(_ROOT / 'src' / _pkg))

import numba  # noqa: E402
import numpy as np  # noqa: E402

from fcev_bringup.direct import direct_loop  # noqa: E402
from fcev_site1.cycle import wltc_class3b  # noqa: E402
from fcev_site1.site import NO1, load_site1_params, site1_step  # noqa: E402
from fcev_site2.params import load_site2_params  # noqa: E402
from fcev_site2.site import NO2, site2_step  # noqa: E402

DT_S = 0.01


@numba.njit(cache=True)
def _loop_site1(p, state, v_ref, dt, out):
    batch = state.shape[0]
    v_now = np.empty(batch)
    v_next = np.empty(batch)
    rx_speed = np.zeros(batch)
    rx_power = np.zeros(batch)
    for k in range(v_ref.shape[0] - 1):
        v_now[:] = v_ref[k]
        v_next[:] = v_ref[k + 1]
        rx_speed[:] = 0.98 * v_ref[k]
        rx_power[:] = 3000.0 * v_ref[k] * (v_ref[k + 1] - v_ref[k]) / dt
        site1_step(p, state, v_now, v_next, rx_speed, rx_power, dt, out)


@numba.njit(cache=True)
def _loop_site2(p, state, torque_series, dt, out):
    batch = state.shape[0]
    torque = np.empty(batch)
    source = np.zeros(batch)
    for k in range(torque_series.shape[0]):
        torque[:] = torque_series[k]
        source[:] = 5000.0
        site2_step(p, state, torque, source, dt, out)


def _best_of(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=3, help='best of this many timings')
    args = parser.parse_args()

    cycle = wltc_class3b()
    _, v_ref = cycle.on_grid(DT_S)
    n = v_ref.shape[0] - 1
    p1, p2 = load_site1_params(), load_site2_params()
    k1, k2 = p1.kernel(), p2.kernel()
    # a torque demand that brakes, coasts and drives at the envelope
    torque_series = 1500.0 * np.sin(np.arange(n) * DT_S * 2 * np.pi / 40.0)

    def site1(batch):
        state, out = p1.initial_state(batch), np.zeros((batch, NO1))
        return lambda: _loop_site1(k1, state, v_ref, DT_S, out)

    def site2(batch):
        state, out = p2.initial_state(batch), np.zeros((batch, NO2))
        return lambda: _loop_site2(k2, state, torque_series, DT_S, out)

    def loop(batch):
        def run():
            s1, s2 = p1.initial_state(batch), p2.initial_state(batch)
            rec1, rec2 = np.zeros((n // 10, batch, NO1)), np.zeros((n // 10, batch, NO2))
            direct_loop(k1, k2, s1, s2, v_ref, DT_S, 10, rec1, rec2)

        return run

    print(f'{n} steps of {DT_S * 1e3:g} ms (WLTC class 3b), best of {args.repeats}')
    print(f'{"kernel":<14}{"batch":>6}{"us/step":>12}{"us/step/run":>14}{"ratio":>8}')
    for name, make in (('site1_step', site1), ('site2_step', site2), ('direct loop', loop)):
        make(1)()  # compile or load from cache
        single = _best_of(make(1), args.repeats) / n * 1e6
        batch16 = _best_of(make(16), args.repeats) / n * 1e6
        print(f'{name:<14}{1:>6}{single:>12.3f}{single:>14.3f}{1.0:>8.3f}')
        print(
            f'{name:<14}{16:>6}{batch16:>12.3f}{batch16 / 16:>14.3f}{batch16 / 16 / single:>8.3f}'
        )

    state, out = p2.initial_state(1), np.zeros((1, NO2))
    torque, source = np.array([300.0]), np.array([0.0])
    calls = 20000
    start = time.perf_counter()
    for _ in range(calls):
        site2_step(k2, state, torque, source, DT_S, out)
    per_call = (time.perf_counter() - start) / calls * 1e6
    print(f'site2_step called from Python (node tick), batch 1: {per_call:.2f} us/call')
    wltc = _best_of(loop(1), 1)
    print(
        f'direct loop, WLTC 1800 s, batch 1: {wltc * 1e3:.1f} ms ({1800.0 / wltc:.0f}x real time)'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
