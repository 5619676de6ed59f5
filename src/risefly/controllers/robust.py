"""The thesis' robust controller, eqs. (3.16)-(3.18) (Chapter 3).

    u  = -D K [e(t) - e(0) + Lambda int_0^t e] - D Pi                       (3.16)
    Pi' = beta Sgn(e),  Pi(0) = 0                                            (3.17)
    K  = I + k_g I + diag(k_d1, ..., k_d(m-1), 0)                            (3.18)

with e = y - y_m (3.2). It reads only e (hence y and y_m) and the signs D of (3.6): never A, B or f.

Sampled-data realisation (the thesis ran Simulink at 1 ms and does not say more): both integrals
are forward-Euler sums of the samples *before* the current one, int_0^{t_k} e = dt sum_{j<k} e_j,
so u_0 = 0 whatever e(0) is; e(0) is the error at the first sample. ``Sgn(0) = 0``. Sec. 3.5
replaces Sgn(e) by tanh(k e) (k = 5 on the rig): ``sign_function="tanh"``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from risefly.controllers.base import Controller
from risefly.controllers.layout import Field, Layout
from risefly.errors import InputError
from risefly.jit import kernel
from risefly.validation import positive_scalar, positive_vector, sign_vector

SGN, TANH = 0, 1

PARAMS = Layout(
    "robust_params",
    [
        Field("mode", doc="0: Sgn(e) (3.17), 1: tanh(k e) (Sec. 3.5)", structure=True),
        Field("tanh_gain", doc="k of tanh(k e)"),
        Field("D", "m", "signs of the SDU decomposition of CB (3.6)"),
        Field("K", "m", "diagonal of K (3.18)"),
        Field("Lambda", "m", "diagonal of Lambda (3.16)"),
        Field("beta", "m", "diagonal of beta (3.17)"),
    ],
    mutable=False,
)
STATE = Layout(
    "robust_state",
    [
        Field("started", doc="0 before the first sample"),
        Field("e0", "m", "e(0) of (3.16)"),
        Field("int_e", "m", "int_0^t e (forward-Euler sum of the previous samples)", integral=True),
        Field("Pi", "m", "Pi of (3.17)", integral=True),
    ],
    mutable=True,
)
robust_params_at = PARAMS.index_function()
robust_state_at = STATE.index_function()


@kernel
def sign_of(mode, kt, v):
    """Sgn(v) (branch-free: at steady state the sign of e flips almost every sample) or tanh(k v)."""
    return (1.0 * (v > 0.0) - 1.0 * (v < 0.0)) if mode == 0.0 else np.tanh(kt * v)


@kernel
def robust_step(params, state, t, dt, e, y, ym, ref, x, u):  # noqa: D103 (documented in module)
    m = e.shape[0]
    P = robust_params_at(params, m)
    S = robust_state_at(state, m)
    if state[S.started] == 0.0:
        for i in range(m):
            state[S.e0 + i] = e[i]
            state[S.int_e + i] = 0.0
            state[S.Pi + i] = 0.0
        state[S.started] = 1.0
    mode = params[P.mode]
    kt = params[P.tanh_gain]
    for i in range(m):
        d = params[P.D + i]
        ei = e[i]
        integ = state[S.int_e + i]
        pi = state[S.Pi + i]
        u[i] = -d * params[P.K + i] * (ei - state[S.e0 + i] + params[P.Lambda + i] * integ) - d * pi
        state[S.int_e + i] = integ + dt * ei
        state[S.Pi + i] = pi + dt * params[P.beta + i] * sign_of(mode, kt, ei)


class RobustController(Controller):
    """Robust RISE-type output-feedback controller (3.16)-(3.17).

    Parameters
    ----------
    D : array_like, shape (m,)
        Diagonal of the sign matrix D of (3.6), entries +-1 (see :func:`risefly.sdu.sdu_decomposition`).
    K, beta, Lambda : float or array_like, shape (m,)
        Diagonals of the positive-definite gain matrices (a scalar means ``value * I``).
    sign_function : {"sgn", "tanh"}
        Sgn(e) of (3.17), or its continuous approximation tanh(k e) of Sec. 3.5.
    tanh_gain : float
        k in tanh(k e).

    Examples
    --------
    >>> ctrl = RobustController(D=[1, 1], K=15, beta=5, Lambda=2)
    >>> ctrl.reset(dt=1e-3)
    >>> u = ctrl.step(0.0, y=[1.0, 0.0], y_m=[0.0, 0.0])
    """

    name = "robust"
    kind = 1
    kernel = robust_step
    param_layout = PARAMS
    state_layout = STATE
    shares_family_gains = True
    reads = frozenset({"y", "y_m"})

    def __init__(
        self, D: object, K: object, beta: object, Lambda: object, sign_function: str = "sgn", tanh_gain: float = 5.0
    ) -> None:
        D = sign_vector(D)
        super().__init__(D.size)
        self.D = D
        self.K = positive_vector(K, "gain K", self.m)
        self.beta = positive_vector(beta, "gain beta", self.m)
        self.Lambda = positive_vector(Lambda, "gain Lambda", self.m)
        if sign_function not in ("sgn", "tanh"):
            raise InputError(f"sign_function must be 'sgn' or 'tanh', got {sign_function!r}")
        self.sign_function = sign_function
        self.tanh_gain = positive_scalar(tanh_gain, "tanh_gain")

    @staticmethod
    def gain_K(m: int, k_g: float, k_d: object = 0.0) -> np.ndarray:
        """Diagonal of K from (3.18): K = (1 + k_g) I + diag(k_d1, ..., k_d(m-1), 0).

        Parameters
        ----------
        m : int
        k_g : float
            Positive gain.
        k_d : float or array_like, shape (m-1,)
            Positive gains (a scalar is broadcast).
        """
        k_g = positive_scalar(k_g, "k_g")
        kd = positive_vector(k_d, "k_d", m - 1, allow_zero=True) if m > 1 else np.zeros(0)
        return 1.0 + k_g + np.append(kd, 0.0)

    def dims(self) -> dict[str, int]:  # noqa: D102
        return {"m": self.m}

    def param_values(self) -> dict[str, Any]:  # noqa: D102
        mode = SGN if self.sign_function == "sgn" else TANH
        return {
            "mode": mode,
            "tanh_gain": self.tanh_gain,
            "D": self.D,
            "K": self.K,
            "Lambda": self.Lambda,
            "beta": self.beta,
        }

    def gains(self) -> dict[str, list[float]]:  # noqa: D102
        return {"K": self.K.tolist(), "beta": self.beta.tolist(), "Lambda": self.Lambda.tolist()}
