"""The neural-network robust controller, eqs. (6.5), (6.11)-(6.13) (Chapter 6).

    u = -D K [e - e(0) + Lambda int e] - D beta int Sgn(e) - D int_0^t N_hat_nn      (6.5)
    N_hat_nn = phi_hat^T sigma(x_d),  sigma = tanh,  x_d = [x_m; x_m'; x_m'']          (6.10)-(6.11)
    phi_hat' = k_n Proj(sigma r^T)                                                    (6.13)

A one-layer functional-link network: phi_hat is 3n x m, column i feeding output i. It is the
learning feedforward of :mod:`risefly.controllers.learning` with feature vector sigma(x_d) and m
blocks (block i in row i), Gamma = k_n I; the integrated update (6.12) is sampled there. The
controller reads e, D and the reference-model signals only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from risefly.controllers.layout import Field
from risefly.controllers.learning import (
    learning_feedforward,
    learning_param_fields,
    learning_state_fields,
    projected_estimate,
    tanh_fast,
)
from risefly.controllers.robust import PARAMS as ROBUST_PARAMS
from risefly.controllers.robust import STATE as ROBUST_STATE
from risefly.controllers.robust import RobustController, robust_step
from risefly.jit import kernel
from risefly.validation import positive_scalar, positive_vector

Q = "3*n"  # length of x_d = [x_m; x_m'; x_m''] (6.10)
PARAMS = ROBUST_PARAMS.extend("neural_params", *learning_param_fields(Q))
STATE = ROBUST_STATE.extend(
    "neural_state", *learning_state_fields(Q), Field("sigma", Q, "sigma(x_d) of (6.11), scratch")
)
neural_params_at = PARAMS.index_function()
neural_state_at = STATE.index_function()


@kernel
def neural_step(params, state, t, dt, e, y, ym, ref, x, u):  # noqa: D103 (documented in module)
    m = e.shape[0]
    n = ref.shape[0] // 3
    q = 3 * n
    P = neural_params_at(params, m, n)
    S = neural_state_at(state, m, P.nb, n)
    first = state[S.started] == 0.0
    robust_step(params, state, t, dt, e, y, ym, ref, x, u)
    f = state[S.sigma : S.sigma + q]  # one view, indexed by the counter: this loop vectorises (tanh_fast)
    for k in range(q):
        f[k] = tanh_fast(ref[k])
    learning_feedforward(params, P, state, S, first, dt, e, params[P.D : P.D + m], params[P.Lambda : P.Lambda + m],
                         f, u)  # fmt: skip


class NeuralRobustController(RobustController):
    """Neural-network robust controller (6.5), (6.11)-(6.13).

    Parameters
    ----------
    D, K, beta, Lambda, sign_function, tanh_gain
        As :class:`RobustController`.
    n : int
        Plant state dimension (the network input x_d has 3n entries).
    k_n : float
        Learning gain of (6.12) (thesis: 10).
    bound : float
        Projection box on the weights |phi_hat_ki| <= bound (the thesis gives none; default 1e4).
    """

    name = "nn_robust"
    kind = 4
    kernel = neural_step
    param_layout = PARAMS
    state_layout = STATE
    reads = frozenset({"y", "y_m", "x_m"})
    reads_second_derivative = True

    def __init__(
        self,
        D: object,
        K: object,
        beta: object,
        Lambda: object,
        n: int,
        k_n: float = 10.0,
        bound: object = 1e4,
        sign_function: str = "sgn",
        tanh_gain: float = 5.0,
    ) -> None:
        super().__init__(D, K, beta, Lambda, sign_function, tanh_gain)
        self.n = int(n)
        self.q = 3 * self.n
        self.k_n = positive_scalar(k_n, "k_n")
        self.bound = positive_vector(bound, "bound", self.q * self.m)

    @classmethod
    def from_spec(cls, spec: dict[str, Any], plant: Any) -> NeuralRobustController:
        """Build for ``plant`` (D from SDU, n from the plant's state dimension)."""
        spec = dict(spec)
        spec.setdefault("n", plant.n)
        return super().from_spec(spec, plant)  # type: ignore[return-value]

    def dims(self) -> dict[str, int]:  # noqa: D102
        return {"m": self.m, "n": self.n, "nb": self.m}

    def param_values(self) -> dict[str, Any]:  # noqa: D102
        p = self.q * self.m
        return {
            **super().param_values(),
            "nb": self.m,
            "rows": np.arange(self.m),
            "Gamma": np.full(p, self.k_n),
            "bound": self.bound,
        }

    @property
    def n_learned(self) -> int:  # noqa: D102
        return self.q * self.m

    def weights(self, state: np.ndarray | None = None) -> np.ndarray:
        """phi_hat as a 3n x m matrix (column i feeds output i), after the last :meth:`step`."""
        if state is None and self._state is None:
            return np.zeros((self.q, self.m))
        return projected_estimate(self.param_fields(), self.state_fields(state)).reshape(self.m, self.q).T

    def gains(self) -> dict[str, Any]:  # noqa: D102
        g = super().gains()
        g["k_n"] = self.k_n
        return g
