"""A per-axis PID rate controller in the PX4 style, the baseline flight-control engineers know.

For output i (one input per output, paired by position, sign d_i of the SDU decomposition so that
a positive command raises its output):

    e_i  = y_m,i - y_i                                    (set-point minus measurement)
    u_i  = d_i [ Kp e_i + I_i + Kd v_i + Kff y_m,i ]
    v_i  = low-pass (time constant tau_d) of -y_i'       (derivative on the measurement: no kick)
    I_i' = Ki e_i, clamped to |I_i| <= i_max, and frozen while |u_i| is at u_max and e_i pushes
           further into the limit (conditional integration anti-windup)

Sampled like the rest of risefly: forward-Euler integral of the previous samples, backward
difference for y', first-order filter discretised as v += dt/(tau_d + dt) (raw - v).
It reads y and y_m only (and D).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from risefly.controllers.base import Controller
from risefly.controllers.layout import Field, Layout
from risefly.errors import InputError
from risefly.jit import kernel
from risefly.validation import as_vector, positive_scalar, positive_vector, sign_vector

PARAMS = Layout(
    "pid_params",
    [
        Field("tau_d", doc="derivative low-pass time constant [s]"),
        Field("D", "m", "signs of the control effectiveness"),
        Field("Kp", "m"),
        Field("Ki", "m"),
        Field("Kd", "m"),
        Field("Kff", "m", "set-point feed-forward"),
        Field("i_max", "m", "integrator clamp"),
        Field("u_max", "m", "output limit of the anti-windup"),
    ],
    mutable=False,
)
STATE = Layout(
    "pid_state",
    [
        Field("started", doc="0 before the first sample"),
        Field("I", "m", "integrator"),
        Field("y_prev", "m", "y of the previous sample"),
        Field("v", "m", "filtered -y'"),
    ],
    mutable=True,
)
pid_params_at = PARAMS.index_function()
pid_state_at = STATE.index_function()


@kernel
def pid_step(params, state, t, dt, e, y, ym, ref, x, u):  # noqa: D103 (documented in module)
    m = e.shape[0]
    P = pid_params_at(params, m)
    S = pid_state_at(state, m)
    if state[S.started] == 0.0:
        for i in range(m):
            state[S.I + i] = 0.0
            state[S.y_prev + i] = y[i]
            state[S.v + i] = 0.0
        state[S.started] = 1.0
    a = dt / (params[P.tau_d] + dt)
    for i in range(m):
        umax = params[P.u_max + i]
        err = -e[i]
        raw = -(y[i] - state[S.y_prev + i]) / dt
        v = state[S.v + i] + a * (raw - state[S.v + i])
        integ = state[S.I + i]
        core = params[P.Kp + i] * err + integ + params[P.Kd + i] * v + params[P.Kff + i] * ym[i]
        out = min(max(core, -umax), umax)
        u[i] = params[P.D + i] * out
        saturated_same_way = (core >= umax and err > 0.0) or (core <= -umax and err < 0.0)
        if not saturated_same_way:
            imax = params[P.i_max + i]
            integ = min(max(integ + dt * params[P.Ki + i] * err, -imax), imax)
        state[S.I + i] = integ
        state[S.y_prev + i] = y[i]
        state[S.v + i] = v


class PIDController(Controller):
    """Per-axis PID rate controller with derivative filter and anti-windup (PX4 style).

    Parameters
    ----------
    D : array_like (m,)
        Signs of the control effectiveness (from the SDU decomposition of CB).
    Kp, Ki, Kd : float or array_like (m,)
        Non-negative gains (Kp > 0).
    Kff : float or array_like (m,)
        Set-point feed-forward gain (default 0).
    i_max : float or array_like (m,)
        Integrator clamp, in input units (default: no clamp).
    u_max : float or array_like (m,)
        Output limit used by the anti-windup (default: none).
    tau_d : float
        Derivative low-pass time constant [s].
    """

    name = "pid"
    kind = 5
    kernel = pid_step
    param_layout = PARAMS
    state_layout = STATE
    reads = frozenset({"y", "y_m"})

    def __init__(
        self,
        D: object,
        Kp: object,
        Ki: object = 0.0,
        Kd: object = 0.0,
        Kff: object = 0.0,
        i_max: object = np.inf,
        u_max: object = np.inf,
        tau_d: float = 0.02,
    ) -> None:
        D = sign_vector(D)
        super().__init__(D.size)
        self.D = D
        self.Kp = positive_vector(Kp, "gain Kp", self.m)
        self.Ki = positive_vector(Ki, "gain Ki", self.m, allow_zero=True)
        self.Kd = positive_vector(Kd, "gain Kd", self.m, allow_zero=True)
        self.Kff = as_vector(Kff, "gain Kff", self.m)
        self.i_max = _limit(i_max, "i_max", self.m)
        self.u_max = _limit(u_max, "u_max", self.m)
        self.tau_d = positive_scalar(tau_d, "tau_d")

    def dims(self) -> dict[str, int]:  # noqa: D102
        return {"m": self.m}

    def param_values(self) -> dict[str, Any]:  # noqa: D102
        return {
            "tau_d": self.tau_d,
            "D": self.D,
            "Kp": self.Kp,
            "Ki": self.Ki,
            "Kd": self.Kd,
            "Kff": self.Kff,
            "i_max": self.i_max,
            "u_max": self.u_max,
        }

    def gains(self) -> dict[str, Any]:  # noqa: D102
        return {"Kp": self.Kp.tolist(), "Ki": self.Ki.tolist(), "Kd": self.Kd.tolist()}


def _limit(value: object, name: str, m: int) -> np.ndarray:
    """Positive limits, one value or m of them; inf means none (so not :func:`as_vector`, which refuses inf)."""
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (m,)).copy()
    except (TypeError, ValueError):
        arr = np.full(0, np.nan)
    if arr.shape != (m,) or np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise InputError(f"{name} must be positive (one value or {m}; inf for none)")
    return arr
