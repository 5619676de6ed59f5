"""Controller side vs JSBSim's own stepping in `risefly fly` (c172p, default manoeuvre).

Controller side = the compiled per-sample call (reference model, controller, limits, anti-windup);
JSBSim side = holding the command for `substeps` JSBSim steps. Both are timed inside the same flights.
"""

import time

from risefly.fdm import fly

fly("c172p", "robust", horizon=2.0)  # compile and load once
print("c172p, 4000 ft, 100 kt, 25 s default manoeuvre, 100 Hz control")
print(f"{'controller':<18}{'substeps':>9}{'controller s':>14}{'JSBSim s':>11}{'ratio':>8}{'wall s':>8}")
for name in ("robust", "robust_optimal", "robust_adaptive", "nn_robust", "pid", "lqr"):
    for substeps in (10, 5):
        best = None
        for _ in range(3):
            t0 = time.perf_counter()
            f = fly("c172p", name, substeps=substeps)
            wall = time.perf_counter() - t0
            if best is None or f.controller_s < best[0]:
                best = (f.controller_s, f.fdm_s, wall)
        c, j, w = best
        print(f"{name:<18}{substeps:>9}{c:>14.4f}{j:>11.4f}{c / j:>8.1%}{w:>8.2f}")
