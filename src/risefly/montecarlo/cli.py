"""``risefly montecarlo SCENARIO``: robustness at scale, failure probabilities with confidence bounds.

Registered in :mod:`risefly.cli` by :func:`add_parser`; :func:`run` executes it. Writes, under
``--out``: ``<controller>/chunk-NNNNNN.parquet`` (one row per run: draw, metrics, pass/fail,
status) and ``<controller>/sweep.json``, ``summary.json``, ``report.html`` and
``worst/<controller>-run<N>.toml`` (replayable). With ``--method subset`` it estimates the failure
probability by subset simulation instead (no per-run files).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

from risefly.errors import InputError


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``montecarlo`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(
        "montecarlo",
        help="fly many drawn plants ([uncertainty] table), failure probability with confidence bounds",
    )
    p.add_argument("scenario", help="shipped scenario name (osprey_montecarlo) or a TOML file with [uncertainty]")
    p.add_argument("--controller", help="controller(s) to fly, comma-separated (default: the scenario's)")
    p.add_argument("--draws", type=int, help="number of runs (default: [uncertainty] draws)")
    p.add_argument("--seed", type=int, help="root seed (default: [uncertainty] seed)")
    p.add_argument("--out", default="risefly-montecarlo", help="results directory; re-running resumes it")
    p.add_argument("--scheduler", help="Dask scheduler tcp://HOST:PORT (default: local, every core)")
    p.add_argument("--workers", type=int, help="local threads (default: every core)")
    p.add_argument("--chunk-size", type=int, default=2000, help="runs per chunk (>= 1000; default 2000)")
    p.add_argument("--horizon", type=float, help="final time [s] of every run")
    p.add_argument("--limits", action="store_true", help="apply the actuator limits")
    p.add_argument("--method", choices=["mc", "subset"], default="mc", help="plain Monte Carlo or subset simulation")
    p.add_argument("--level-size", type=int, default=2000, help="subset simulation: samples per level")
    p.add_argument("--worst", type=int, default=3, help="worst runs written as replay scenarios (default 3)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run)
    return p


def _clean(obj: Any) -> Any:
    """JSON-safe copy: non-finite floats become the strings "inf", "-inf", "nan"."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return "nan" if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    return obj


def run(args: argparse.Namespace) -> int:
    """Run ``risefly montecarlo``; returns the exit code."""
    from risefly.montecarlo.sweep import Sweep, SweepSpec
    from risefly.montecarlo.uncertainty import check_draws
    from risefly.preflight import announce

    t0 = time.perf_counter()
    if args.draws is not None:
        check_draws(args.draws)
    if args.seed is not None and args.seed < 0:
        raise InputError(f"--seed must be a non-negative integer, got {args.seed}")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    overrides: dict[str, Any] = {}
    if args.horizon is not None:
        overrides["horizon"] = args.horizon
    if args.limits:
        overrides["limits"] = {"apply": True}
    names = [c.strip() for c in (args.controller or "").split(",") if c.strip()] or [None]
    specs = [SweepSpec(args.scenario, name, overrides, args.draws, args.seed, args.chunk_size) for name in names]
    if args.scheduler:
        from risefly.montecarlo.runner import connect

        connect(args.scheduler).close()  # unreachable: one line, exit 2, before any work
    sweeps = [Sweep(spec) for spec in specs]
    warnings: list[str] = []  # pre-flight (risefly check) on each nominal scenario, before any run
    for sweep in sweeps:
        warnings += announce(sweep.scenario, prefix=f"{sweep.scenario.controller.name}: " if len(sweeps) > 1 else "")
    if args.method == "subset":
        return _subset(args, sweeps, t0, warnings)
    return _plain(args, sweeps, t0, warnings)


def _plain(args: argparse.Namespace, sweeps: list, t0: float, warnings: list[str]) -> int:
    from risefly.montecarlo import store
    from risefly.montecarlo.report import worst_runs, write_html
    from risefly.montecarlo.runner import run_sweep
    from risefly.montecarlo.stats import summarize

    out = Path(args.out)
    summaries: dict[str, Any] = {}
    frames: dict[str, Any] = {}
    worst: dict[str, list[Path]] = {}
    timing: dict[str, Any] = {}
    scenario_name = ""
    for sweep in sweeps:
        name = sweep.scenario.controller.name
        scenario_name = sweep.scenario.name
        outcome = run_sweep(sweep.spec, out / name, args.scheduler, args.workers, progress=not args.no_progress)
        frame = store.read_results(out / name, sweep.n_chunks)
        if len(frame) != sweep.draws or frame["run"].nunique() != sweep.draws:
            raise InputError(f"{out / name} holds {len(frame)} rows for {sweep.draws} runs; remove it and re-run")
        frames[name] = frame
        summaries[name] = summarize(frame, sweep.model.names)
        worst[name] = worst_runs(sweep, frame, out / "worst", args.worst) if args.worst > 0 else []
        timing[name] = {
            "seconds": outcome.seconds,
            "chunks_computed": outcome.chunks_computed,
            "chunks_resumed": outcome.chunks_resumed,
        }
    report = write_html(out / "report.html", f"risefly montecarlo: {scenario_name}", summaries, frames, worst)
    payload = {
        "scenario": scenario_name,
        "out": str(out),
        "report": str(report),
        "controllers": {n: {**summaries[n], **timing[n], "worst_runs": [str(p) for p in worst[n]]} for n in summaries},
        "timing": {"total_s": time.perf_counter() - t0},
        "warnings": warnings,
    }
    (out / "summary.json").write_text(json.dumps(_clean(payload), indent=1) + "\n")
    if args.json:
        print(json.dumps(_clean(payload)))
        return 0
    lines = [f"{scenario_name}: {', '.join(summaries)}  ->  {report}"]
    head = f"{'controller':<20}{'runs':>9}{'failed':>8}{'p = k/n':>11}{'Clopper-Pearson 95 %':>26}{'CVaR 1 %':>11}"
    lines += [head, "-" * len(head)]
    for n, s in summaries.items():
        f = s["failure"]
        cp = f"[{f['clopper_pearson'][0]:.3g}, {f['clopper_pearson'][1]:.3g}]"
        lines.append(f"{n:<20}{f['runs']:>9}{f['failures']:>8}{f['p_hat']:>11.3g}{cp:>26}{s['cvar']['1%']:>11.4g}")
        top = list(s["sensitivity"].items())[:3]
        lines.append(
            "    drives failures most (Spearman rho with the error): "
            + ", ".join(f"{k} {v['error']:+.2f}" for k, v in top)
        )
    print("\n".join(lines))
    return 0


def _subset(args: argparse.Namespace, sweeps: list, t0: float, warnings: list[str]) -> int:
    import numpy as np

    from risefly.montecarlo.rare import subset_simulation
    from risefly.montecarlo.sweep import Sweep

    results = {}
    threads = args.workers or os.cpu_count() or 1
    for sweep in sweeps:
        sweep.warm_up()

        def g(Z: np.ndarray, sweep: Sweep = sweep) -> np.ndarray:
            return sweep.evaluate(sweep.model.values(Z), threads)["score"]

        res = subset_simulation(g, len(sweep.model.variables), args.level_size, seed=sweep.model.seed)
        results[sweep.scenario.controller.name] = {
            "p": res.p,
            "cov": res.cov,
            "interval_95": list(res.interval),
            "thresholds": res.thresholds,
            "level_p": res.level_p,
            "evaluations": res.evaluations,
            "acceptance": res.acceptance,
        }
    payload = {
        "scenario": args.scenario,
        "method": "subset",
        "controllers": results,
        "timing": {"total_s": time.perf_counter() - t0},
        "warnings": warnings,
    }
    if args.json:
        print(json.dumps(_clean(payload)))
    else:
        for n, r in results.items():
            print(
                f"{n}: P(failure) = {r['p']:.3g}  (c.o.v. {r['cov']:.2f}, 95 % [{r['interval_95'][0]:.3g}, "
                f"{r['interval_95'][1]:.3g}])  {r['evaluations']} runs, {len(r['level_p'])} levels"
            )
    sys.stdout.flush()
    return 0
