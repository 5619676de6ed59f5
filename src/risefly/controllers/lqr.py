"""LQR with integral action that is *given* the true A and B: an oracle baseline.

It shows the price of not knowing the model: the robust family uses only D. With the tracking
error e = y - y_m integrated in xi (xi' = e), the gain comes from the Riccati equation of the
augmented system (python-control's ``lqr``)

    z = [x - x_m; xi],   z' = [[A, 0], [C, 0]] z + [B; 0] u,   J = int z^T Q z + u^T R u,

and the law adds a model-matching feed-forward from the reference model,

    u = -K_x (x - x_m) - K_xi xi + B^+ (x_m' - A x_m),

B^+ the pseudo-inverse (exact matching when x_m' - A x_m lies in the range of B). It reads x,
x_m and x_m': the one controller here that needs full state and the true model.

With ``dt`` given, the gain is designed for the sampled loop instead: the augmented system is
discretised (zero-order hold, ``scipy.signal.cont2discrete``) and the discrete Riccati equation
solved (python-control's ``dlqr``, weights Q dt, R dt). At the thesis' 1 ms the two designs agree;
at 100 Hz on a JSBSim aircraft the continuous design saturates every surface (README).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from risefly.controllers.base import Controller
from risefly.controllers.layout import Field, Layout
from risefly.errors import InputError
from risefly.jit import kernel
from risefly.validation import as_matrix, positive_scalar

PARAMS = Layout(
    "lqr_params",
    [
        Field("n", dim=True, doc="plant state dimension"),
        Field("Kx", "m*n", "state gain, row-major"),
        Field("Kxi", "m*m", "integral gain, row-major"),
        Field("F1", "m*n", "B^+, row-major"),
        Field("F2", "m*n", "B^+ A, row-major"),
    ],
    mutable=False,
)
STATE = Layout(
    "lqr_state", [Field("started", doc="0 before the first sample"), Field("xi", "m", "int e")], mutable=True
)
lqr_params_at = PARAMS.index_function()
lqr_state_at = STATE.index_function()


@kernel
def lqr_step(params, state, t, dt, e, y, ym, ref, x, u):  # noqa: D103 (documented in module)
    m = e.shape[0]
    P = lqr_params_at(params, m)
    S = lqr_state_at(state, m)
    n = P.n
    state[S.started] = 1.0
    for i in range(m):
        acc = 0.0
        for j in range(n):
            acc -= params[P.Kx + i * n + j] * (x[j] - ref[j])
            acc += params[P.F1 + i * n + j] * ref[n + j] - params[P.F2 + i * n + j] * ref[j]
        for j in range(m):
            acc -= params[P.Kxi + i * m + j] * state[S.xi + j]
        u[i] = acc
    for i in range(m):
        state[S.xi + i] += dt * e[i]


class LQRController(Controller):
    """Oracle LQR servo with integral action (see module docstring).

    Parameters
    ----------
    A, B, C : array_like
        The *true* plant matrices (this baseline is allowed them).
    q_x, q_i, r : float
        Weights: Q = diag(q_x I_n, q_i I_m), R = r I_m.
    dt : float, optional
        Sample time of the loop: design the discrete-time LQR for it (default: continuous design).
    """

    name = "lqr"
    kind = 6
    kernel = lqr_step
    param_layout = PARAMS
    state_layout = STATE
    reads = frozenset({"y", "y_m", "x_m", "x"})

    def __init__(
        self,
        A: object,
        B: object,
        C: object,
        q_x: float = 1.0,
        q_i: float = 1e6,
        r: float = 1e-2,
        dt: float | None = None,
    ) -> None:
        import control

        A = as_matrix(A, "A")
        n = A.shape[0]
        B = as_matrix(B, "B", (n, None))
        C = as_matrix(C, "C", (None, n))
        super().__init__(B.shape[1])
        m = self.m
        Aa = np.block([[A, np.zeros((n, m))], [C, np.zeros((m, m))]])
        Ba = np.vstack([B, np.zeros((m, m))])
        self.q_x, self.q_i, self.r = (positive_scalar(v, k) for v, k in ((q_x, "q_x"), (q_i, "q_i"), (r, "r")))
        Q = np.diag(np.concatenate((np.full(n, self.q_x), np.full(m, self.q_i))))
        self.dt = None if dt is None else positive_scalar(dt, "dt")
        try:
            if self.dt is None:
                K, _, _ = control.lqr(Aa, Ba, Q, self.r * np.eye(m))
            else:
                from scipy.signal import cont2discrete

                Ad, Bd, *_ = cont2discrete((Aa, Ba, np.eye(n + m), np.zeros((n + m, m))), self.dt, method="zoh")
                K, _, _ = control.dlqr(Ad, Bd, Q * self.dt, self.r * self.dt * np.eye(m))
        except Exception as exc:  # python-control raises several types for unstabilisable pairs
            raise InputError(f"lqr: no stabilising solution for this plant ({type(exc).__name__})") from None
        self.Kx, self.Kxi = np.asarray(K[:, :n]), np.asarray(K[:, n:])
        Bp = np.linalg.pinv(B)
        self.F1, self.F2 = Bp, Bp @ A
        self.n = n

    @classmethod
    def from_spec(cls, spec: dict[str, Any], plant: Any) -> LQRController:
        """Build for ``plant`` from its true A, B, C (the oracle's privilege)."""
        spec = dict(spec)
        for key, val in (("A", plant.A), ("B", plant.B), ("C", plant.C)):
            spec.setdefault(key, val)
        return super().from_spec(spec, plant)  # type: ignore[return-value]

    def dims(self) -> dict[str, int]:  # noqa: D102
        return {"m": self.m, "n": self.n}

    def param_values(self) -> dict[str, Any]:  # noqa: D102
        return {"n": self.n, "Kx": self.Kx, "Kxi": self.Kxi, "F1": self.F1, "F2": self.F2}

    def gains(self) -> dict[str, Any]:  # noqa: D102
        out: dict[str, Any] = {"q_x": self.q_x, "q_i": self.q_i, "r": self.r}
        if self.dt is not None:
            out["dt"] = self.dt
        return out
