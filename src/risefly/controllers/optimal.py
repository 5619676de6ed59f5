"""The robust optimal controller, eqs. (4.19)-(4.20) (Chapter 4).

    u     = -D W_hat - D R^-1 e                                               (4.19)
    W_hat = K [e(t) - e(0) + Lambda int_0^t e] + beta int_0^t Sgn(e)           (4.20)

W_hat is exactly the robust law's bracket (3.16)-(3.17), so the kernel runs the robust kernel and
adds -D R^-1 e, the optimal part u* = -R^-1 e of (4.17) (minimiser of (4.7) for Q = R^-1). It
reads e and D only. Sampling conventions are those of :mod:`risefly.controllers.robust`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from risefly.controllers.layout import Field
from risefly.controllers.robust import PARAMS as ROBUST_PARAMS
from risefly.controllers.robust import STATE as ROBUST_STATE
from risefly.controllers.robust import RobustController, robust_step
from risefly.jit import kernel
from risefly.validation import spd_matrix

PARAMS = ROBUST_PARAMS.extend("optimal_params", Field("Rinv", "m*m", "R^-1 of (4.19), row-major (= Q, (4.17))"))
optimal_params_at = PARAMS.index_function()


@kernel
def optimal_step(params, state, t, dt, e, y, ym, ref, x, u):  # noqa: D103 (documented in module)
    m = e.shape[0]
    robust_step(params, state, t, dt, e, y, ym, ref, x, u)
    P = optimal_params_at(params, m)
    Rinv = params[P.Rinv : P.Rinv + m * m]  # a view indexed by loop counters: vectorises (see learning.py)
    for i in range(m):
        acc = 0.0
        for j in range(m):
            acc += Rinv[i * m + j] * e[j]
        u[i] -= params[P.D + i] * acc


class RobustOptimalController(RobustController):
    """Robust optimal controller (4.19)-(4.20) with weight R (and Q = R^-1, eq. (4.17)).

    Parameters
    ----------
    D, K, beta, Lambda, sign_function, tanh_gain
        As :class:`RobustController`.
    R : float, array_like (m,) or (m, m)
        Symmetric positive-definite input weight of (4.8) (a scalar means ``R * I``).
    """

    name = "robust_optimal"
    kind = 2
    kernel = optimal_step
    param_layout = PARAMS
    state_layout = ROBUST_STATE

    def __init__(
        self,
        D: object,
        K: object,
        beta: object,
        Lambda: object,
        R: object = 1.0,
        sign_function: str = "sgn",
        tanh_gain: float = 5.0,
    ) -> None:
        super().__init__(D, K, beta, Lambda, sign_function, tanh_gain)
        self.R = spd_matrix(R, self.m, "R")
        self.Q = np.linalg.inv(self.R)  # (4.17): Q = R^-1

    def param_values(self) -> dict[str, Any]:  # noqa: D102
        return {**super().param_values(), "Rinv": self.Q}

    def gains(self) -> dict[str, Any]:  # noqa: D102
        g = super().gains()
        g["R"] = np.diag(self.R).tolist() if np.allclose(self.R, np.diag(np.diag(self.R))) else self.R.tolist()
        return g
