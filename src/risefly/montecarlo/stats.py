"""Statistics of a sweep: failure probability with intervals, quantiles, CVaR, sensitivity.

- Failures k of n runs: the point estimate k/n and two-sided intervals at the chosen confidence,
  Clopper-Pearson (exact) and Wilson (score), both from ``scipy.stats.binomtest``; plus the
  one-sided Clopper-Pearson upper bound (k = 0 gives about 3/n at 95 %).
- Quantiles of the worst-axis relative RMS error max_j rms(e_j)/rms(y_m,j) (a diverged run counts
  as +inf) with the "higher" rule (an observed value, no interpolation into inf).
- CVaR_alpha: the mean of the worst alpha fraction of that error (the ceil(alpha n) largest
  values), the worst-case measure of safe-control-gym, at alpha = 5 % and 1 %.
- Sensitivity: Spearman's rank correlation between each drawn parameter and (a) the worst-axis
  error, (b) the failure indicator. Ranks make it invariant to monotone transforms of either side
  (a parameter drawn log-uniformly ranks like its logarithm) and diverged runs simply rank
  highest; |rho| orders the parameters by how monotonically they drive the error or the failures.
  It sees monotone effects only: a parameter that fails runs at both ends of its range scores low.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

QUANTILES = (0.5, 0.9, 0.99, 0.999)
SCORE = "worst_relative_rms_error"


def failure_intervals(k: int, n: int, confidence: float = 0.95) -> dict[str, Any]:
    """k/n with Clopper-Pearson and Wilson intervals and the one-sided upper bound."""
    res = stats.binomtest(int(k), int(n))
    cp = res.proportion_ci(confidence_level=confidence, method="exact")
    wi = res.proportion_ci(confidence_level=confidence, method="wilson")
    upper = 1.0 if k >= n else float(stats.beta.ppf(confidence, k + 1, n - k))
    return {
        "failures": int(k),
        "runs": int(n),
        "p_hat": k / n,
        "confidence": confidence,
        "clopper_pearson": [float(cp.low), float(cp.high)],
        "wilson": [float(wi.low), float(wi.high)],
        "upper_bound_one_sided": upper,
    }


def cvar(values: np.ndarray, alpha: float) -> float:
    """Mean of the worst ``alpha`` fraction of ``values`` (the ceil(alpha n) largest)."""
    v = np.sort(np.asarray(values, dtype=float))[::-1]
    k = max(1, math.ceil(alpha * v.size))
    top = v[:k]
    return math.inf if np.isinf(top).any() else float(np.mean(top))


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rho (0 when either side is constant)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if np.all(x == x[0]) or np.all(y == y[0]):
        return 0.0
    y = np.where(np.isnan(y), np.inf, y)
    return float(stats.spearmanr(x, y).statistic)


def summarize(frame: Any, variables: Sequence[str], confidence: float = 0.95) -> dict[str, Any]:
    """The statistics of one controller's sweep (a DataFrame of its rows).

    Returns
    -------
    dict
        ``failure`` (see :func:`failure_intervals`), ``diverged``, ``quantiles`` and ``cvar`` of
        the worst-axis relative error, ``sensitivity`` (parameter -> Spearman rho with the error
        and with failure, sorted by the larger |rho|).
    """
    passed = frame["passed"].to_numpy()
    score = frame[SCORE].to_numpy(dtype=float)
    n = int(passed.size)
    k = int(np.sum(~passed))
    fail = (~passed).astype(float)
    sens = {
        name: {"error": spearman(frame[name].to_numpy(), score), "failure": spearman(frame[name].to_numpy(), fail)}
        for name in variables
    }
    order = sorted(sens, key=lambda nm: -max(abs(sens[nm]["error"]), abs(sens[nm]["failure"])))
    return {
        "failure": failure_intervals(k, n, confidence),
        "diverged": int(np.sum(frame["status"].to_numpy() != "ok")),
        "quantiles": {f"{q:g}": float(np.quantile(score, q, method="higher")) for q in QUANTILES},
        "max": float(np.max(score)),
        "cvar": {"5%": cvar(score, 0.05), "1%": cvar(score, 0.01)},
        "sensitivity": {name: sens[name] for name in order},
    }
