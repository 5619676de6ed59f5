"""Generated lanes against flying each lane by its kernel: runs per second, per law, in one run.

Workload: the shipped sweep ``osprey_montecarlo`` (the Osprey 10 s run of Sec. 3.4.1 with its drawn
plants), ``--runs`` runs a call, best of ``--repeat``, one thread, for every shipped law and for the
docs' own law (docs/howto/examples/my_laws.py, a deadzone PI nobody wrote lanes for).

- *generated*: ``Sweep.evaluate`` as risefly runs it, the law's lanes generated from its kernel
  (:mod:`risefly.montecarlo.lanegen`);
- *lane by lane*: the same batched loop, the law stepped by its kernel once per lane on that lane's
  column in place (strided views, no copies, the kernel inlined): a good loop for a law without
  lanes, faster than the fallback the engine used to have (which copied each lane's signals). It is
  written here, in the benchmark, and runs in a child process with a cache folder of its own (its
  machine code has the product's type signature, which it must not replace in the product's cache).

Both fly the same draws; their metrics are checked to agree to 1e-12 before times are compared.
Usage: python benchmarks/bench_lanes.py [--runs 256] [--repeat 3] [--laws robust,pid,...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

EXAMPLES = Path(__file__).resolve().parent.parent / "docs" / "howto" / "examples"

LANE_BY_LANE = """
from risefly.controllers.dispatch import controller_step
from risefly.jit import loop

TAG = {tag!r}


@loop
def lanes(params, state, t, dt, e, y, ym, ref, x, u, scr):
    for ll in range(params.shape[1]):
        controller_step(TAG, params[:, ll], state[:, ll], t, dt, e[:, ll], y[:, ll], ym, ref, x[:, ll], u[:, ll])
"""


def measure(law: str, runs: int, repeat: int, lane_by_lane: bool) -> dict:
    """Best seconds per run of ``Sweep.evaluate`` and the metric columns (one process)."""
    from risefly.montecarlo import batched
    from risefly.montecarlo.sweep import Sweep, SweepSpec

    sweep = Sweep(SweepSpec("osprey_montecarlo", controller=law, draws=runs))
    if lane_by_lane:
        from risefly.controllers.dispatch import kind_tag

        folder = Path(tempfile.mkdtemp(prefix="risefly-lbl-"))
        (folder / "lbl_lanes.py").write_text(LANE_BY_LANE.format(tag=kind_tag(sweep.scenario.controller.kind)))
        sys.path.insert(0, str(folder))
        import lbl_lanes

        class ByLane:
            function = lbl_lanes.lanes
            scratch_rows = 1

        batched.lanes_for = lambda cls: ByLane  # the loop's typing asks batched for the law's lanes
    values = sweep.model.values(sweep.chunk_normals(0))
    cols = sweep.evaluate(values[:2])  # compile or load
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        cols = sweep.evaluate(values)
        best = min(best, time.perf_counter() - t0)
    keys = [k for k in cols if k.startswith(("rms_", "std_", "mse", "J"))]
    return {"s_per_run": best / runs, "metrics": {k: np.asarray(cols[k], float).tolist() for k in keys}}


def main() -> None:  # noqa: D103
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--laws", default="")
    ap.add_argument("--child", default="")
    args = ap.parse_args()
    if args.child:  # the lane-by-lane measurement, in its own process and cache folder
        print(json.dumps(measure(args.child, args.runs, args.repeat, lane_by_lane=True)))
        return
    sys.path.insert(0, str(EXAMPLES))
    os.environ["RISEFLY_CONTROLLERS"] = "my_laws"
    os.environ["PYTHONPATH"] = os.pathsep.join([str(EXAMPLES), os.environ.get("PYTHONPATH", "")])
    from risefly.controllers import CONTROLLERS

    laws = args.laws.split(",") if args.laws else list(CONTROLLERS)
    print(f"{'law':18s} {'generated':>12s} {'lane by lane':>13s} {'ratio':>6s}   agreement")
    with tempfile.TemporaryDirectory(prefix="risefly-lbl-cache-") as cache:
        for law in laws:
            gen = measure(law, args.runs, args.repeat, lane_by_lane=False)
            env = {**os.environ, "NUMBA_CACHE_DIR": cache}
            env.pop("RISEFLY_NUMBA_ROOT", None)
            out = subprocess.run([sys.executable, __file__, "--child", law, "--runs", str(args.runs), "--repeat",
                                  str(args.repeat)], env=env, capture_output=True, text=True, check=True)  # fmt: skip
            lbl = json.loads(out.stdout.strip().splitlines()[-1])
            worst = max(
                float(np.max(np.abs(np.subtract(gen["metrics"][k], v)) / np.maximum(np.abs(v), 1e-300)))
                for k, v in lbl["metrics"].items()
            )
            if not worst <= 1e-12:
                raise SystemExit(f"{law}: generated and lane-by-lane metrics differ by {worst:.1e} (relative)")
            g, b = gen["s_per_run"] * 1e3, lbl["s_per_run"] * 1e3
            print(f"{law:18s} {g:9.3f} ms {b:10.3f} ms {b / g:6.2f}×   {worst:.1e}", flush=True)


if __name__ == "__main__":
    main()
