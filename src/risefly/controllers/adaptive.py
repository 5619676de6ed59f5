"""The robust adaptive controller, eqs. (5.5)-(5.8) (Chapter 5), and its regressor (5.13)-(5.23).

    u = -D K [e - e(0) + Lambda int e] - D beta int Sgn(e) - D int_0^t Y psi_hat        (5.5)
    psi_hat' = Proj(Gamma Y^T r)                                                         (5.8)

(the integrated update (5.7) and its sampling are in :mod:`risefly.controllers.learning`).

Derivation of Y (the printed (5.16)-(5.19) have typos: psi_3 where psi_4 belongs in the 4th and
11th blocks of (5.16), A_m^(7,8) where A_m^(7,5) belongs in the 4th entry of (5.19)). From (5.15),
with x_m'' = A_m x_m' + B_m u_m',

    N_ad = M C A x_m' - M C A_m x_m' - M C B_m u_m' = M [ (C A) x_m' - C x_m'' ],

so row j of N_ad is Sigma . psi_j with the known feature vector (the thesis' Sigma, (5.19))

    Sigma = [ -(C x_m'')_1, ..., -(C x_m'')_m,  x_m'_k for every pair (l, k) with (C A)_lk != 0 ]

and the unknown constants psi_j = [ M_j1, ..., M_jm,  M_jl (C A)_lk for the same pairs ] (5.17).
Which pairs can be non-zero is structure, not numbers: the decoupled longitudinal/lateral
subsystems of (2.2)/(2.10) give 16 pairs for the Osprey (q = 20) and 4 for the twin rotor (q = 6);
a plant without declared structure uses all m n pairs.

(5.6) asks for Y psi = N_ad - D (U - I) D Y psi_hat, i.e. with psi_hat -> psi, D U D (Y psi) = N_ad.
Solved from the last row up ((5.13)-(5.14): (Y psi)_m = N_ad,m),

    (Y psi)_i = N_ad,i - d_i sum_{l>i} U_il d_l (Y psi)_l
              = sum over increasing index paths i = a_0 < a_1 < ... < a_s of
                prod_t (-d_{a_t} U_{a_t a_(t+1)} d_{a_(t+1)}) Sigma . psi_{a_s}.

Each path is one block of Y: row i of Y holds Sigma once for every path that starts at i, and
the block's parameter is (product of U's and signs) * psi_(path end) ((5.16): 15 paths for
m = 4, so p = 15 * 20 = 300; 3 paths for m = 2, p = 3 * 6 = 18). The sign of each product is
absorbed into the unknown parameter, so every block of Y is +Sigma. The tests check
Y psi + D (U - I) D Y psi = N_ad for known matrices.

The controller reads e, D, C and the reference-model signals only: never A, B or f.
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
)
from risefly.controllers.robust import PARAMS as ROBUST_PARAMS
from risefly.controllers.robust import STATE as ROBUST_STATE
from risefly.controllers.robust import RobustController, robust_step
from risefly.errors import InputError
from risefly.jit import kernel
from risefly.models.plant import Plant
from risefly.sdu import sdu_decomposition
from risefly.validation import as_matrix, positive_vector

Q = "m+npairs"  # length of Sigma (5.19)
PARAMS = ROBUST_PARAMS.extend(
    "adaptive_params",
    Field("C", "m*n", "the known output matrix, row-major"),
    Field("npairs", dim=True, doc="number of structural (C A) pairs (output, state)"),
    Field("pair_k", "npairs", "state index k of each pair: Sigma holds x_m'_k", structure=True),
    *learning_param_fields(Q),
)
STATE = ROBUST_STATE.extend("adaptive_state", *learning_state_fields(Q), Field("sigma", Q, "Sigma of (5.19), scratch"))
adaptive_params_at = PARAMS.index_function()
adaptive_state_at = STATE.index_function()


def regressor_paths(m: int) -> list[tuple[int, ...]]:
    """All increasing index paths, grouped by start row, in the thesis' order (5.16)."""
    out: list[tuple[int, ...]] = []

    def walk(path: tuple[int, ...]) -> None:
        out.append(path)
        for nxt in range(path[-1] + 1, m):
            walk((*path, nxt))

    for i in range(m):
        walk((i,))
    return out


def regressor_features(
    C: np.ndarray, pairs: list[tuple[int, int]], xm_dot: np.ndarray, xm_ddot: np.ndarray
) -> np.ndarray:
    """Sigma of (5.19): [-(C x_m'')_j for each output j, x_m'_k for each pair (l, k)]."""
    return np.concatenate((-(C @ xm_ddot), [xm_dot[k] for _, k in pairs]))


def regressor_matrix(sigma: np.ndarray, m: int) -> np.ndarray:
    """The dense Y (m x p) of (5.18): row i holds sigma once per path starting at i."""
    paths = regressor_paths(m)
    q = sigma.size
    Y = np.zeros((m, len(paths) * q))
    for b, path in enumerate(paths):
        Y[path[0], b * q : (b + 1) * q] = sigma
    return Y


def true_parameters(plant: Plant, pairs: list[tuple[int, int]] | None = None) -> np.ndarray:
    """The ideal psi (5.16)-(5.17) of a *known* plant (for tests and studies, never for control)."""
    pairs = plant.output_state_pairs() if pairs is None else pairs
    S, D, U = sdu_decomposition(plant.omega)
    M = np.linalg.inv(S)
    CA = plant.C @ plant.A
    m = plant.m
    psi_rows = [np.concatenate((M[j], [M[j, l] * CA[l, k] for l, k in pairs])) for j in range(m)]
    blocks = []
    for path in regressor_paths(m):
        coef = 1.0
        for a, b in zip(path[:-1], path[1:], strict=True):
            coef *= -D[a] * U[a, b] * D[b]
        blocks.append(coef * psi_rows[path[-1]])
    return np.concatenate(blocks)


@kernel
def adaptive_step(params, state, t, dt, e, y, ym, ref, x, u):  # noqa: D103 (documented in module)
    m = e.shape[0]
    n = ref.shape[0] // 3
    P = adaptive_params_at(params, m, n)
    S = adaptive_state_at(state, m, P.nb, P.npairs)
    first = state[S.started] == 0.0
    robust_step(params, state, t, dt, e, y, ym, ref, x, u)
    q = m + P.npairs
    Cm = params[P.C : P.C + m * n]  # a view indexed by loop counters: vectorises (see learning.py)
    for j in range(m):
        acc = 0.0
        for k in range(n):
            acc += Cm[j * n + k] * ref[2 * n + k]
        state[S.sigma + j] = -acc
    for t_ in range(P.npairs):
        state[S.sigma + m + t_] = ref[n + int(params[P.pair_k + t_])]
    learning_feedforward(params, P, state, S, first, dt, e, params[P.D : P.D + m], params[P.Lambda : P.Lambda + m],
                         state[S.sigma : S.sigma + q], u)  # fmt: skip


class RobustAdaptiveController(RobustController):
    """Robust adaptive controller (5.5)-(5.8) with the regressor derived in the module docstring.

    Parameters
    ----------
    D, K, beta, Lambda, sign_function, tanh_gain
        As :class:`RobustController`.
    C : array_like (m, n)
        The known output matrix (the only plant matrix the thesis allows the controller).
    pairs : list of (output, state)
        Structural (C A) pattern, see :meth:`risefly.models.Plant.output_state_pairs`.
    Gamma : float or array_like (p,)
        Diagonal of the positive-definite adaptation gain (thesis: 2 I_300 for the Osprey).
    bound : float or array_like (p,)
        Projection box |psi_hat_i| <= bound_i (the thesis gives none; default 1e4).
    """

    name = "robust_adaptive"
    kind = 3
    kernel = adaptive_step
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
        C: object,
        pairs: list[tuple[int, int]],
        Gamma: object = 2.0,
        bound: object = 1e4,
        sign_function: str = "sgn",
        tanh_gain: float = 5.0,
    ) -> None:
        super().__init__(D, K, beta, Lambda, sign_function, tanh_gain)
        self.C = as_matrix(C, "C", (self.m, None))
        n = self.C.shape[1]
        self.pairs = [(int(j), int(k)) for j, k in pairs]
        if any(not (0 <= j < self.m and 0 <= k < n) for j, k in self.pairs):
            raise InputError("adaptive regressor pairs must be (output, state) indices inside C's shape")
        self.q = self.m + len(self.pairs)
        self.paths = regressor_paths(self.m)
        self.p = len(self.paths) * self.q
        self.Gamma = _gain_vector(Gamma, self.p, "Gamma")
        self.bound = positive_vector(bound, "bound", self.p)

    @classmethod
    def from_spec(cls, spec: dict[str, Any], plant: Plant) -> RobustAdaptiveController:
        """Build for ``plant``: D from SDU, C and the structural pairs from the plant."""
        spec = dict(spec)
        spec.setdefault("C", plant.C)
        spec.setdefault("pairs", plant.output_state_pairs())
        return super().from_spec(spec, plant)  # type: ignore[return-value]

    def dims(self) -> dict[str, int]:  # noqa: D102
        return {"m": self.m, "n": self.C.shape[1], "npairs": len(self.pairs), "nb": len(self.paths)}

    def param_values(self) -> dict[str, Any]:  # noqa: D102
        return {
            **super().param_values(),
            "C": self.C,
            "npairs": len(self.pairs),
            "pair_k": [k for _, k in self.pairs],
            "nb": len(self.paths),
            "rows": [path[0] for path in self.paths],
            "Gamma": self.Gamma,
            "bound": self.bound,
        }

    @property
    def n_learned(self) -> int:  # noqa: D102
        return self.p

    def estimate(self, state: np.ndarray | None = None) -> np.ndarray:
        """psi_hat after the last :meth:`step` (or from a record's ``meta["controller_state"]``)."""
        if state is None and self._state is None:
            return np.zeros(self.p)
        return projected_estimate(self.param_fields(), self.state_fields(state))

    def gains(self) -> dict[str, Any]:  # noqa: D102
        g = super().gains()
        g["Gamma"] = float(self.Gamma[0]) if np.all(self.Gamma == self.Gamma[0]) else self.Gamma.tolist()
        return g


def _gain_vector(value: object, p: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 2:
        if arr.shape != (p, p):
            raise InputError(f"{name} must be {p}x{p}, got {arr.shape[0]}x{arr.shape[1]}")
        if not np.allclose(arr, np.diag(np.diag(arr))):
            raise InputError(f"{name} must be diagonal (give its diagonal)")
        arr = np.diag(arr)
    if np.any(~np.isfinite(arr)) or np.any(arr <= 0):
        raise InputError(f"{name} must be positive definite: every diagonal entry > 0")
    return positive_vector(arr, name, p)
