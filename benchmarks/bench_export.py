"""Nanoseconds per controller step: the exported C (double and float) against the numba kernel.

Usage: python benchmarks/bench_export.py [--repeat N]

Both step through the same recorded inputs (the shipped ``osprey`` scenario's 10 s run, 10 001
samples) in a compiled loop: the C through its shared library's replay loop (``-O2``, ISO C99),
the kernel through a numba loop calling the same ``controller_step`` the engine inlines. Best of
N replays each, all in one process; also prints the Cortex-M4 code size and RAM where
``arm-none-eabi-gcc`` is installed. Compare numbers from one run only.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
from numba import njit

from risefly.controllers.dispatch import FAST, controller_step, kind_tag
from risefly.engine import simulate
from risefly.export.binding import CController
from risefly.export.generator import generate
from risefly.export.layout import LAYOUTS
from risefly.export.target import arm_compiler, cortex_m4_size
from risefly.export.verify import replay_of
from risefly.scenario import load_scenario


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FAST)
def replay(tag, params, state, dt, Y, YM, REF, reads, U):
    m = Y.shape[1]
    e = np.zeros(m)
    u = np.zeros(m)
    xv = np.zeros(REF.shape[1] // 3)
    none = np.empty(0)
    for k in range(Y.shape[0]):
        for i in range(m):
            e[i] = Y[k, i] - YM[k, i]
        controller_step(tag, params, state, k * dt, dt, e, Y[k], YM[k], REF[k] if reads else none, xv, u)
        for i in range(m):
            U[k, i] = u[i]


def best_of(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=30)
    args = ap.parse_args()
    rows = []
    n = 0
    for name in LAYOUTS:
        sc = load_scenario("osprey", {"controller": {"name": name}})
        ctl = sc.controller
        rec = simulate(sc.plant, ctl, sc.reference, sc.x0, sc.options)
        rep = replay_of(rec, sc.reference, sc.options)
        reads = bool(ctl.reads & {"x_m"})
        n = rep.y.shape[0]
        tag, params = kind_tag(ctl.kind), ctl.params()
        U = np.zeros_like(rep.y)

        def kernel(ctl=ctl, tag=tag, params=params, rep=rep, reads=reads, U=U) -> None:
            replay(tag, params, ctl.initial_state(), rep.dt, rep.y, rep.y_m, rep.ref, reads, U)  # a fresh state

        kernel()  # compile / load the cache
        t_kernel = best_of(kernel, args.repeat)
        times = {}
        for precision in ("double", "float"):
            c = CController(ctl, rep.dt, precision)
            ref = rep.ref if reads else None

            def run_c(c=c, rep=rep, ref=ref) -> None:
                c.reset(rep.dt)
                c.run(rep.y, rep.y_m, ref)

            run_c()
            times[precision] = best_of(run_c, args.repeat)
        rows.append((name, t_kernel / n * 1e9, times["double"] / n * 1e9, times["float"] / n * 1e9))
    print(f"ns per step, best of {args.repeat} replays of {n} samples (osprey, m = 4, n = 8)")
    print(f"{'controller':<18}{'numba kernel':>14}{'C double':>10}{'C float':>10}{'C double / kernel':>19}")
    for name, k, d, f in rows:
        print(f"{name:<18}{k:>14.1f}{d:>10.1f}{f:>10.1f}{d / k:>19.2f}")
    if arm_compiler() is None:
        print("\nCortex-M4 sizes: arm-none-eabi-gcc not installed")
        return
    print("\nCortex-M4 (-mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os), bytes")
    print(f"{'controller':<18}{'precision':>10}{'code':>7}{'params':>8}{'flash':>7}{'RAM (state)':>13}")
    with tempfile.TemporaryDirectory() as tmp:
        for precision in ("float", "double"):
            for name in LAYOUTS:
                sc = load_scenario("osprey", {"controller": {"name": name}})
                s = cortex_m4_size(generate(sc.controller, sc.options.dt, precision, sc.name), tmp)
                print(f"{name:<18}{precision:>10}{s.code:>7}{s.params:>8}{s.flash:>7}{s.state:>13}")


if __name__ == "__main__":
    main()
