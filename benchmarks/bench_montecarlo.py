"""Runs per second per core: the batched Monte Carlo engine against the single-run engine, in one run.

Workload: the Osprey 10 s robust run of Sec. 3.4.1 (shipped scenario ``osprey``: x0 of (3.29),
gains (3.30)-(3.31), dt = 1 ms, Euler, gust on) flown on plants whose every non-zero A and B entry
is drawn uniformly within +-30 % (the robustness study's perturbation), the controller designed on
the nominal model. Both engines fly the same draws and their metrics are checked to agree (1e-12)
before any time is compared; each figure is the best of ``--repeat`` rounds on one thread.

- single-run engine, loop only: ``simulate()``'s own ``simulate_s`` (no start-up, no metrics);
- single-run engine, per run: ``simulate()`` + ``compute_metrics()`` wall time;
- batched engine: ``Sweep.evaluate`` on ``--batch`` runs (draw -> plants -> metrics, all included).

``--end-to-end N`` also times ``risefly montecarlo`` on N runs (every core, results on disk).
Usage: python benchmarks/bench_montecarlo.py [--repeat 3] [--batch 2048] [--single 40] [--end-to-end 0]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from risefly.engine import simulate
from risefly.metrics import compute_metrics
from risefly.montecarlo.sweep import Sweep, SweepSpec
from risefly.scenario import build_scenario, read_scenario
from risefly.tuning import write_scenario


def bench_scenario(directory: Path) -> str:
    data, _ = read_scenario("osprey")
    box = {"distribution": "uniform", "lo": -0.3, "hi": 0.3, "mode": "relative"}
    data["uncertainty"] = {"draws": 100000, "seed": 1, "parameter": [{"target": "A", **box}, {"target": "B", **box}]}
    data["requirement"] = {"no_divergence": True, "worst_relative_rms_error": 1.0}
    return str(write_scenario(data, directory / "bench_montecarlo.toml"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--batch", type=int, default=2048)
    ap.add_argument("--single", type=int, default=40)
    ap.add_argument("--end-to-end", type=int, default=0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-mc-"))
    try:
        path = bench_scenario(tmp)
        sweep = Sweep(SweepSpec(path, chunk_size=args.batch))
        values = sweep.model.values(sweep.chunk_normals(0))
        sweep.warm_up()
        # agreement first: the first runs of the batch through both engines
        check = sweep.evaluate(values[:16])
        worst = 0.0
        scenarios = [build_scenario(sweep.scenario_data(values[r])) for r in range(args.single)]
        for r in range(16):
            sc = scenarios[r]
            mt = compute_metrics(simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options), sc.Q, sc.R)
            for name, val in mt.rms_error.items():
                worst = max(worst, abs(check[f"rms_error.{name}"][r] - val) / abs(val))
        assert worst <= 1e-12, worst
        best_loop = best_wall = best_batch = np.inf
        for _ in range(args.repeat):
            loop = 0.0
            t0 = time.perf_counter()
            for sc in scenarios:
                rec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
                compute_metrics(rec, sc.Q, sc.R)
                loop += rec.simulate_s
            best_wall = min(best_wall, (time.perf_counter() - t0) / len(scenarios))
            best_loop = min(best_loop, loop / len(scenarios))
            t0 = time.perf_counter()
            sweep.evaluate(values, threads=1)
            best_batch = min(best_batch, (time.perf_counter() - t0) / len(values))
        print(
            f"Osprey 10 s robust runs, +-30 % A/B draws, one thread (best of {args.repeat}); "
            f"metrics agree to {worst:.1e}"
        )
        print(f"  single-run engine, loop only      : {1 / best_loop:8.0f} runs/s/core ({best_loop * 1e3:.3f} ms/run)")
        print(f"  single-run engine, run + metrics  : {1 / best_wall:8.0f} runs/s/core ({best_wall * 1e3:.3f} ms/run)")
        print(
            f"  batched engine ({args.batch} runs a call) : {1 / best_batch:8.0f} runs/s/core "
            f"({best_batch * 1e3:.3f} ms/run)"
        )
        print(f"  batched / single loop only        : {best_loop / best_batch:8.2f} x")
        print(f"  batched / single run + metrics    : {best_wall / best_batch:8.2f} x")
        if args.end_to_end:
            out = tmp / "sweep"
            cmd = [
                sys.executable,
                "-m",
                "risefly.cli",
                "montecarlo",
                path,
                "--draws",
                str(args.end_to_end),
                "--chunk-size",
                "5000",
                "--out",
                str(out),
                "--no-progress",
                "--json",
                "--worst",
                "1",
            ]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            total = time.perf_counter() - t0
            files = list((out / "robust").glob("chunk-*.parquet"))
            print(
                f"  end to end: {args.end_to_end} runs on {os.cpu_count()} cores in {total:.1f} s "
                f"({args.end_to_end / total:.0f} runs/s), {len(files)} Parquet chunks on disk"
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
