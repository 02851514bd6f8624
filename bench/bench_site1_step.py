"""Cost of one site1_step call: from Python (ROS node path) and inside an njit loop (engine path).

Run:  PYTHONPATH=src/fcev_site1 NUMBA_CACHE_DIR=/tmp/numba_cache python bench/bench_site1_step.py
"""

from __future__ import annotations

import time

import numba
import numpy as np

from fcev_site1.cycle import wltc_class3b
from fcev_site1.site import NO1, load_site1_params, site1_step


@numba.njit(cache=True)
def _loop(p, state, v, p_req, dt, out):
    n = v.size
    batch = state.shape[0]
    vr = np.empty(batch)
    vn = np.empty(batch)
    pr = np.empty(batch)
    for j in range(n):
        vr[:] = v[j]
        vn[:] = v[min(j + 1, n - 1)]
        pr[:] = p_req[j]
        site1_step(p, state, vr, vn, vr, pr, dt, out)


def main() -> None:
    params = load_site1_params()
    k = params.kernel()
    dt = 0.01
    _, v = wltc_class3b().on_grid(dt)
    p_req = 1600.0 * 1.05 * np.append(np.diff(v) / dt, 0.0) * v / 0.83
    for batch in (1, 16):
        state = params.initial_state(batch)
        out = np.zeros((batch, NO1))
        x = np.full(batch, 10.0)
        pr = np.full(batch, 20000.0)
        site1_step(k, state, x, x, x, pr, dt, out)
        n = 20000
        t0 = time.perf_counter()
        for _ in range(n):
            site1_step(k, state, x, x, x, pr, dt, out)
        py_us = (time.perf_counter() - t0) / n * 1e6
        state = params.initial_state(batch)
        _loop(k, state, v[:10], p_req[:10], dt, out)
        state = params.initial_state(batch)
        t0 = time.perf_counter()
        _loop(k, state, v, p_req, dt, out)
        loop_s = time.perf_counter() - t0
        print(
            f"batch {batch:2d}: python call {py_us:6.2f} us/step | njit loop "
            f"{loop_s / v.size * 1e6:6.3f} us/step, WLTC 1800 s at dt={dt} s in {loop_s * 1e3:.1f} ms"
        )


if __name__ == "__main__":
    main()
