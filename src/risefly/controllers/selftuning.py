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

from risefly.controllers.layout import Field
from risefly.controllers.robust import PARAMS as ROBUST_PARAMS
from risefly.controllers.robust import STATE as ROBUST_STATE
from risefly.controllers.robust import RobustController
from risefly.errors import InputError
from risefly.jit import kernel
from risefly.validation import positive_scalar

PARAMS = ROBUST_PARAMS.extend(
    "selftuning_params",
    Field("gamma_K", doc="adaptation rate of K"),
    Field("gamma_beta", doc="adaptation rate of beta"),
    Field("tau_r", doc="time constant of the low-pass on r [s]"),
    Field("K_max", "m", "ceiling of K(t)"),
    Field("beta_max", "m", "ceiling of beta(t)"),
)
STATE = ROBUST_STATE.extend(
    "selftuning_state",
    Field("K_t", "m", "K(t), starts at K"),
    Field("beta_t", "m", "beta(t), starts at beta"),
    Field("e_prev", "m", "e of the previous sample"),
    Field("r_f", "m", "low-pass filtered r = e' + Lambda e"),
)
selftuning_params_at = PARAMS.index_function()
selftuning_state_at = STATE.index_function()


@kernel
def selftuning_step(params, state, t, dt, e, y, ym, ref, x, u):  # noqa: D103 (documented in module)
    m = e.shape[0]
    P = selftuning_params_at(params, m)
    S = selftuning_state_at(state, m)
    a = dt / (params[P.tau_r] + dt)
    if state[S.started] == 0.0:
        for i in range(m):
            state[S.e0 + i] = e[i]
            state[S.int_e + i] = 0.0
            state[S.Pi + i] = 0.0
            state[S.K_t + i] = params[P.K + i]
            state[S.beta_t + i] = params[P.beta + i]
            state[S.e_prev + i] = e[i]
            state[S.r_f + i] = 0.0
        state[S.started] = 1.0
    mode, kt = params[P.mode], params[P.tanh_gain]
    for i in range(m):
        d = params[P.D + i]
        lam = params[P.Lambda + i]
        k = state[S.K_t + i]
        beta = state[S.beta_t + i]
        ei = e[i]
        u[i] = -d * k * (ei - state[S.e0 + i] + lam * state[S.int_e + i]) - d * state[S.Pi + i]
        state[S.int_e + i] += dt * ei
        if mode == 0.0:  # Sgn(e) of (3.17), branch-free; tanh(k e) of Sec. 3.5 otherwise
            s = 1.0 * (ei > 0.0) - 1.0 * (ei < 0.0)
        else:
            s = np.tanh(kt * ei)
        state[S.Pi + i] += dt * beta * s
        r_raw = (ei - state[S.e_prev + i]) / dt + lam * ei  # r = e' + Lambda e, backward difference
        r = state[S.r_f + i] + a * (r_raw - state[S.r_f + i])  # low-pass: removes the Sgn chatter
        state[S.r_f + i] = r
        state[S.e_prev + i] = ei
        state[S.K_t + i] = min(k + dt * params[P.gamma_K] * r * r, params[P.K_max + i])
        state[S.beta_t + i] = min(beta + dt * params[P.gamma_beta] * abs(r), params[P.beta_max + i])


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
    wide_lanes = False  # its lanes ran 5 % slower in 512-bit vectors (the performance page)
    kernel = selftuning_step
    param_layout = PARAMS
    state_layout = STATE
    flyable = False  # a tuning law: tune on a model (risefly tune), then fly the frozen gains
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

    def param_values(self) -> dict[str, Any]:  # noqa: D102
        return {
            **super().param_values(),
            "gamma_K": self.gamma_K,
            "gamma_beta": self.gamma_beta,
            "tau_r": self.tau_r,
            "K_max": self.K_max,
            "beta_max": self.beta_max,
        }

    def tuned_gains(self, state: np.ndarray | None = None) -> dict[str, Any]:
        """K and beta reached so far (from ``state``, or the last Python-stepped state)."""
        if (state is None and self._state is None) or self.state_fields(state).started[0] == 0.0:
            return {"K": self.K.tolist(), "beta": self.beta.tolist()}
        S = self.state_fields(state)
        return {"K": S.K_t.tolist(), "beta": S.beta_t.tolist()}

    def gains(self) -> dict[str, Any]:  # noqa: D102
        g = super().gains()
        g.update({"gamma_K": self.gamma_K, "gamma_beta": self.gamma_beta})
        return g
