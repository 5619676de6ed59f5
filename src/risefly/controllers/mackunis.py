"""The MacKunis (2009) robust dynamic-inversion controller the thesis compares with, eq. (3.35).

    u = - int alpha u - Omega_hat^-1 [ -(k_s + I) e + (k_s + I) e(0)
                                       - int (Y_A theta_hat_A + alpha (k_s + I) e) - int beta Sgn(e) ]   (3.35)

with a constant estimate Omega_hat = C B_hat of the high-frequency gain.

Assumptions the thesis leaves open, decided here:

- **Error sign.** (3.35) only stabilises with e = y_m - y (with the thesis' e = y - y_m its
  inversion term is positive feedback), so this controller uses e_M = y_m - y = -e internally.
- **B_hat.** The nominal B by default (``B_scale = 1``); ``B_scale`` (scalar or per input)
  multiplies its columns to show the effect of estimation error. The thesis criticises exactly
  this need for B_hat; the robust family uses only D.
- **Adaptive term Y_A theta_hat_A** ("depends on x_m, x_m' and e"): a linear-in-parameters
  feedforward with regressor f = [x_m; x_m'] (one block per output) and gradient update
  theta_hat_A' = Proj(Gamma_A Y_A^T (e_M' + alpha e_M)), sampled in integrated form exactly like
  the thesis' own adaptive law (:mod:`risefly.controllers.learning`).
- **Gains** are not given for Table 7.2: defaults alpha = 2 I (the thesis' Lambda, for a like-for-
  like comparison), k_s = 30 I (the smallest of 10, 30, 50 that makes the lightly damped twin-rotor
  pitch axis track), beta = 20 I (the thesis family's Table 7.1 value), Gamma_A = 1.
- Sampling: forward-Euler integrals of previous samples, as for the other controllers.

It reads y, y_m, the reference signals and its constant estimate Omega_hat, never A or f.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from risefly.controllers.base import Controller
from risefly.controllers.layout import Field, Layout
from risefly.controllers.learning import learning_feedforward, learning_param_fields, learning_state_fields
from risefly.errors import InputError
from risefly.jit import kernel
from risefly.validation import as_matrix, as_vector, positive_scalar, positive_vector

Q = "2*n"  # regressor [x_m; x_m']
PARAMS = Layout(
    "mackunis_params",
    [
        Field("alpha", "m", "alpha of (3.35)"),
        Field("ks1", "m", "k_s + 1 of (3.35)"),
        Field("beta", "m", "beta of (3.35)"),
        Field("Omega_inv", "m*m", "Omega_hat^-1 = (C B_hat)^-1, row-major"),
        Field("minus_ones", "m", "-1 per output: the learning term enters with D = -I"),
        *learning_param_fields(Q),
    ],
    mutable=False,
)
STATE = Layout(
    "mackunis_state",
    [
        Field("started", doc="0 before the first sample"),
        Field("e0", "m", "e_M(0)"),
        Field("Iu", "m", "int alpha u", integral=True),
        Field("Iy", "m", "int alpha (k_s + I) e_M", integral=True),
        Field("Is", "m", "int beta Sgn(e_M)", integral=True),
        Field("eM", "m", "e_M = y_m - y"),
        Field("ff", "m", "int Y_A theta_hat_A, scratch"),
        *learning_state_fields(Q),
        Field("f", Q, "regressor [x_m; x_m'], scratch"),
    ],
    mutable=True,
)
mackunis_params_at = PARAMS.index_function()
mackunis_state_at = STATE.index_function()


@kernel
def mackunis_step(params, state, t, dt, e, y, ym, ref, x, u):  # noqa: D103 (documented in module)
    m = e.shape[0]
    n = ref.shape[0] // 3
    q = 2 * n
    P = mackunis_params_at(params, m, n)
    S = mackunis_state_at(state, m, P.nb, n)
    first = state[S.started] == 0.0
    for i in range(m):
        state[S.eM + i] = -e[i]
        if first:
            state[S.e0 + i] = -e[i]
            state[S.Iu + i] = 0.0
            state[S.Iy + i] = 0.0
            state[S.Is + i] = 0.0
    state[S.started] = 1.0
    for k in range(n):
        state[S.f + k] = ref[k]
        state[S.f + n + k] = ref[n + k]
    # ff = int_0^t Y_A theta_hat_A (learning_feedforward subtracts D Xi; D = -1 here)
    for i in range(m):
        state[S.ff + i] = 0.0
    eM = state[S.eM : S.eM + m]
    minus_ones = params[P.minus_ones : P.minus_ones + m]
    alpha = params[P.alpha : P.alpha + m]
    learning_feedforward(
        params, P, state, S, first, dt, eM, minus_ones, alpha, state[S.f : S.f + q], state[S.ff : S.ff + m]
    )
    for i in range(m):
        acc = 0.0
        for j in range(m):
            bracket = params[P.ks1 + j] * (state[S.eM + j] - state[S.e0 + j]) + state[S.Iy + j] + state[S.Is + j] \
                + state[S.ff + j]  # fmt: skip
            acc += params[P.Omega_inv + i * m + j] * bracket
        u[i] = -params[P.alpha + i] * state[S.Iu + i] + acc
    for i in range(m):
        ei = state[S.eM + i]
        s = 1.0 * (ei > 0.0) - 1.0 * (ei < 0.0)
        state[S.Iu + i] += dt * u[i]
        state[S.Iy + i] += dt * params[P.alpha + i] * params[P.ks1 + i] * ei
        state[S.Is + i] += dt * params[P.beta + i] * s


class MacKunis2009Controller(Controller):
    """MacKunis (2009) dynamic-inversion controller (3.35), see module docstring.

    Parameters
    ----------
    Omega_hat : array_like (m, m)
        Constant estimate C B_hat of the high-frequency gain (must be invertible).
    n : int
        Plant state dimension (the adaptive regressor uses [x_m; x_m']).
    alpha, k_s, beta : float or array_like (m,)
        Diagonal positive gains.
    Gamma_A : float
        Adaptation gain of the Y_A theta_hat_A term.
    bound : float
        Projection box of theta_hat_A.
    """

    name = "mackunis2009"
    kind = 7
    kernel = mackunis_step
    param_layout = PARAMS
    state_layout = STATE
    reads = frozenset({"y", "y_m", "x_m"})

    def __init__(
        self,
        Omega_hat: object,
        n: int,
        alpha: object = 2.0,
        k_s: object = 30.0,
        beta: object = 20.0,
        Gamma_A: float = 1.0,
        bound: float = 1e4,
    ) -> None:
        Om = as_matrix(Omega_hat, "Omega_hat")
        if Om.shape[0] != Om.shape[1]:
            raise InputError("Omega_hat must be square (one output per input)")
        super().__init__(Om.shape[0])
        if abs(np.linalg.det(Om)) < 1e-12 * max(1.0, np.abs(Om).max()) ** self.m:
            raise InputError("Omega_hat = C B_hat is singular: the dynamic inversion needs it invertible")
        self.Omega_hat = Om
        self.n = int(n)
        self.alpha = positive_vector(alpha, "alpha", self.m)
        self.k_s = positive_vector(k_s, "k_s", self.m)
        self.beta = positive_vector(beta, "beta", self.m)
        self.Gamma_A = positive_scalar(Gamma_A, "Gamma_A")
        self.bound = positive_scalar(bound, "bound")

    @classmethod
    def from_spec(cls, spec: dict[str, Any], plant: Any) -> MacKunis2009Controller:
        """Build for ``plant``: Omega_hat = C B_hat with B_hat = B scaled per input by ``B_scale``."""
        spec = dict(spec)
        scale = as_vector(spec.pop("B_scale", 1.0), "B_scale", plant.m)
        spec.setdefault("Omega_hat", plant.C @ (plant.B * scale[None, :]))
        spec.setdefault("n", plant.n)
        return super().from_spec(spec, plant)  # type: ignore[return-value]

    def dims(self) -> dict[str, int]:  # noqa: D102
        return {"m": self.m, "n": self.n, "nb": self.m}

    def param_values(self) -> dict[str, Any]:  # noqa: D102
        p = self.m * 2 * self.n
        return {
            "alpha": self.alpha,
            "ks1": self.k_s + 1.0,
            "beta": self.beta,
            "Omega_inv": np.linalg.inv(self.Omega_hat),
            "minus_ones": -np.ones(self.m),
            "nb": self.m,
            "rows": np.arange(self.m),
            "Gamma": np.full(p, self.Gamma_A),
            "bound": np.full(p, self.bound),
        }

    @property
    def n_learned(self) -> int:  # noqa: D102
        return 2 * self.n * self.m

    def gains(self) -> dict[str, Any]:  # noqa: D102
        return {
            "alpha": self.alpha.tolist(),
            "k_s": self.k_s.tolist(),
            "beta": self.beta.tolist(),
            "Gamma_A": self.Gamma_A,
        }
