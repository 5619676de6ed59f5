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
from numba import njit

from risefly.controllers.learning import estimate_from_state, learning_feedforward, learning_state_size, tanh_fast
from risefly.controllers.robust import FAST, RobustController, robust_step
from risefly.validation import positive_scalar, positive_vector


@njit(cache=True, nogil=True, error_model="numpy", inline="always", fastmath=FAST)
def neural_step(params, state, t, dt, e, y, ym, ref, x, u):  # noqa: D103 (documented in module)
    # params: [robust (2 + 4m), learning block];  state: [robust (1 + 3m), learning block, sigma (3n)]
    m = e.shape[0]
    q = ref.shape[0]
    first = state[0] == 0.0
    robust_step(params, state, t, dt, e, y, ym, ref, x, u)
    po = 2 + 4 * m
    so = 1 + 3 * m
    fo = so + learning_state_size(m, m, q)
    f = state[fo : fo + q]  # one view, indexed by the counter: this loop vectorises (tanh_fast)
    for k in range(q):
        f[k] = tanh_fast(ref[k])
    learning_feedforward(params, po, state, so, first, dt, e, params[2 : 2 + m], params[2 + 2 * m : 2 + 3 * m], f, q, u)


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

    def params(self) -> np.ndarray:  # noqa: D102
        p = self.q * self.m
        return np.concatenate((super().params(), [self.m], np.arange(self.m), np.full(p, self.k_n), self.bound))

    def initial_state(self) -> np.ndarray:  # noqa: D102
        return np.zeros(1 + 3 * self.m + learning_state_size(self.m, self.m, self.q) + self.q)

    @property
    def n_learned(self) -> int:  # noqa: D102
        return self.q * self.m

    def weights(self, state: np.ndarray | None = None) -> np.ndarray:
        """phi_hat as a 3n x m matrix (column i feeds output i), after the last :meth:`step`."""
        st = self._state if state is None else state
        if st is None:
            return np.zeros((self.q, self.m))
        return estimate_from_state(self.params(), 2 + 4 * self.m, st, 1 + 3 * self.m, self.q).reshape(self.m, self.q).T

    def gains(self) -> dict[str, Any]:  # noqa: D102
        g = super().gains()
        g["k_n"] = self.k_n
        return g
