"""Loop cost per simulated second and peak memory against the horizon (shipped ``osprey`` scenario).

Usage: python benchmarks/bench_horizon.py

Each horizon runs in a fresh process (peak RSS is per process): best of 3 loop times
(``timing.simulate_s``: the loop alone) with metrics streamed and no record, and once with the
full record for comparison. Prints ms per simulated second and its ratio to the 10 s run's.
"""

from __future__ import annotations

import json
import subprocess
import sys

CHILD = """
import json, resource, sys
from dataclasses import replace
from risefly.scenario import load_scenario
from risefly.engine import simulate
H, record = float(sys.argv[1]), sys.argv[2] == "1"
sc = load_scenario("osprey", {"horizon": H})
opt = replace(sc.options, record=record)
simulate(sc.plant, sc.controller, sc.reference, sc.x0, replace(opt, horizon=1.0))  # load the compiled code
best = min(simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt).simulate_s for _ in range(3))
print(json.dumps({"loop_s": best, "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def measure(horizon: float, record: bool) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(horizon), "1" if record else "0"], check=True,
                         capture_output=True, text=True).stdout  # fmt: skip
    return json.loads(out)


def main() -> None:
    print(f"{'horizon':>9} {'record':>7} {'loop':>10} {'per sim. s':>11} {'vs 10 s':>8} {'peak RSS':>9}")
    base = None
    for horizon, record in ((10.0, False), (100.0, False), (1000.0, False), (3600.0, False), (1000.0, True)):
        r = measure(horizon, record)
        per_s = r["loop_s"] / horizon * 1e3
        base = base or per_s
        print(f"{horizon:>8.0f}s {str(record):>7} {r['loop_s']:>8.3f} s {per_s:>8.3f} ms {per_s / base:>7.2f}x "
              f"{r['rss_mb']:>6.0f} MB")  # fmt: skip


if __name__ == "__main__":
    main()
