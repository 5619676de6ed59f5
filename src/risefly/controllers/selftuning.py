"""Self-tuning gains for the robust controller: tune online, freeze, re-run (thesis Sec. 3.3-3.4).

The thesis tuned K and beta with the algorithm of Bidikli et al. (CDC 2013, ACC 2014) and froze the
converged values (3.30). Those laws are not printed in the thesis and could not be found in the
reference material available here, so risefly uses a law **designed here**, stated plainly:

    K_i'    = gamma_K    r_i^2,      K_i(0)    = K_i,0
    beta_i' = gamma_beta |r_i|,      beta_i(0) = beta_i,0,     r_i = e_i' + Lambda_i e_i

inside the robust law (3.16)-(3.17) (u = -D K(t)[e - e(0) + Lambda int e] - D Pi,
Pi' = beta(t) Sgn(e)). Lyapunov motivation (not a proof): Theorem 3.3.1 needs beta_i above
unknown bounds (3.25)-(3.26) and k_g large enough that the residual sum rho^2/(4 k_g) is small.
Adding (1/(2 gamma)) (g_i - g_i*)^2 for each gain g to the Lyapunov function of Appendix A, the
standard adaptive-gain argument cancels the cross terms with g_i' = gamma |r_i| (beta) and
gamma r_i^2 (k_g). r is not measurable in continuous time; in the sampled loop it is estimated
by the backward difference r_k = (e_k - e_(k-1))/dt + Lambda e_k, low-pass filtered (tau_r,
default 20 ms) because the Sgn term makes e alternate at half the sampling rate.

A law driven by e instead of r was tried first and rejected on measurement: on the Osprey
(K = beta = 1 start, gamma_K = 1e4, gamma_beta = 1e3) it raised the velocity K to 1.75e4, where
K |Omega_ii| dt exceeds 1, and the frozen velocity RMS error came out worse than with the gains
(3.30) (0.147 against 0.138). The r-driven gains are non-decreasing and grow only while the loop
is away from r = 0, i.e. during transients; the Sgn chatter keeps a slow residual growth, so the procedure is
"one tuning run, freeze, re-run" (:mod:`risefly.tuning`), not repeated tuning runs. Too large
rates push a channel past the sampled-data stability limit (K |Omega_ii| dt ~ 2) during the
tuning run; the tuner detects the divergence and says so.

Optional ceilings ``K_max``, ``beta_max`` project the gains onto a box (K_i <= K_max,i, beta_i <=
beta_max,i; default none): a tuner that knows the sampled-loop limit K |Omega_ii| dt < 2 only by its
scale (e.g. from a linearisation, :mod:`risefly.fdm.flight`) stays inside it; the projection keeps
the adaptive-gain argument intact (the gains stay non-decreasing and bounded).

Sampling: gains updated after each sample (forward Euler), like the integrals of (3.16)-(3.17).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from risefly.controllers.robust import FAST, RobustController
from risefly.errors import InputError
from risefly.validation import positive_scalar


@njit(cache=True, nogil=True, error_model="numpy", inline="always", fastmath=FAST)
def selftuning_step(params, state, t, dt, e, y, ym, ref, x, u):  # noqa: D103 (documented in module)
    # params: [mode, tanh_gain, D, K0, Lambda, beta0, gamma_K, gamma_beta, tau_r, K_max(m), beta_max(m)]
    # state:  [started, e0, int_e, Pi, K(t), beta(t), e_prev, r_filtered]
    m = e.shape[0]
    gk = params[2 + 4 * m]
    gb = params[3 + 4 * m]
    a = dt / (params[4 + 4 * m] + dt)
    if state[0] == 0.0:
        for i in range(m):
            state[1 + i] = e[i]
            state[1 + m + i] = 0.0
            state[1 + 2 * m + i] = 0.0
            state[1 + 3 * m + i] = params[2 + m + i]
            state[1 + 4 * m + i] = params[2 + 3 * m + i]
            state[1 + 5 * m + i] = e[i]
            state[1 + 6 * m + i] = 0.0
        state[0] = 1.0
    for i in range(m):
        d = params[2 + i]
        lam = params[2 + 2 * m + i]
        k = state[1 + 3 * m + i]
        beta = state[1 + 4 * m + i]
        ei = e[i]
        u[i] = -d * k * (ei - state[1 + i] + lam * state[1 + m + i]) - d * state[1 + 2 * m + i]
        if params[0] == 0.0:
            s = 1.0 * (ei > 0.0) - 1.0 * (ei < 0.0)
        else:
            s = np.tanh(params[1] * ei)
        state[1 + m + i] += dt * ei
        state[1 + 2 * m + i] += dt * beta * s
        r_raw = (ei - state[1 + 5 * m + i]) / dt + lam * ei  # r = e' + Lambda e, backward difference
        r = state[1 + 6 * m + i] + a * (r_raw - state[1 + 6 * m + i])  # low-pass: removes the Sgn chatter
        state[1 + 6 * m + i] = r
        state[1 + 5 * m + i] = ei
        state[1 + 3 * m + i] = min(k + dt * gk * r * r, params[5 + 4 * m + i])
        state[1 + 4 * m + i] = min(beta + dt * gb * abs(r), params[5 + 5 * m + i])


def _ceiling(value: object, name: str, m: int) -> np.ndarray:
    """A gain ceiling: one value or m values, each > 0; +inf (no ceiling) allowed, NaN not."""
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float).ravel(), (m,)).copy()
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number or {m} numbers") from None
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise InputError(f"{name} must be positive (inf for no ceiling), got {arr.tolist()}")
    return arr


class SelfTuningRobustController(RobustController):
    """The robust controller with the online gain law of the module docstring.

    Parameters
    ----------
    D, K, beta, Lambda, sign_function, tanh_gain
        As :class:`RobustController`; K and beta are the *initial* gains.
    gamma_K, gamma_beta : float
        Adaptation rates of K and beta.
    tau_r : float
        Time constant [s] of the low-pass on the estimated r: the Sgn term makes e alternate at
        half the sampling rate, and that chatter must not drive the gains.
    K_max, beta_max : float or array_like, optional
        Ceilings of the tuned gains (projection); default none.
    """

    name = "robust_selftuning"
    kind = 8
    shares_family_gains = True

    def __init__(
        self,
        D: object,
        K: object,
        beta: object,
        Lambda: object,
        gamma_K: float = 100.0,
        gamma_beta: float = 100.0,
        tau_r: float = 0.02,
        sign_function: str = "sgn",
        tanh_gain: float = 5.0,
        K_max: object = np.inf,
        beta_max: object = np.inf,
    ) -> None:
        super().__init__(D, K, beta, Lambda, sign_function, tanh_gain)
        self.tau_r = positive_scalar(tau_r, "tau_r")
        self.K_max = _ceiling(K_max, "K_max", self.m)
        self.beta_max = _ceiling(beta_max, "beta_max", self.m)
        self.gamma_K = positive_scalar(gamma_K, "gamma_K")
        self.gamma_beta = positive_scalar(gamma_beta, "gamma_beta")

    def params(self) -> np.ndarray:  # noqa: D102
        return np.concatenate(
            (super().params(), [self.gamma_K, self.gamma_beta, self.tau_r], self.K_max, self.beta_max)
        )

    def initial_state(self) -> np.ndarray:  # noqa: D102
        return np.zeros(1 + 7 * self.m)

    def tuned_gains(self, state: np.ndarray | None = None) -> dict[str, Any]:
        """K and beta reached so far (from ``state``, or the last Python-stepped state)."""
        st = self._state if state is None else state
        m = self.m
        if st is None or st[0] == 0.0:
            return {"K": self.K.tolist(), "beta": self.beta.tolist()}
        return {"K": st[1 + 3 * m : 1 + 4 * m].tolist(), "beta": st[1 + 4 * m : 1 + 5 * m].tolist()}

    def gains(self) -> dict[str, Any]:  # noqa: D102
        g = super().gains()
        g.update({"gamma_K": self.gamma_K, "gamma_beta": self.gamma_beta})
        return g
