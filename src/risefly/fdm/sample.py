"""The controller side of one flight sample, compiled: reference model, controller, limits, anti-windup.

One call per control sample (one dispatch from Python) does what the engine's loop does between
two plant steps: y_m = C x_m; the reference signals [x_m, x_m', x_m''] for the controllers that
read them; the controller kernel (:func:`risefly.controllers.dispatch.controller_step`); the
command clipped to the actuator range; and the exact ZOH step x_m <- A_d x_m + B_d u_m(t_k).

Anti-windup (the thesis' robust family: every controller whose layouts have the fields ``D``
(params), ``int_e`` and ``Pi`` (state), found by name, :func:`anti_windup_fields`): conditional
integration. When channel i saturates and this sample's increments of int e and Pi pushed u_i
further out, they are undone by restoring the values from before the sample. With K, Lambda,
beta > 0 both increments have the sign of e_i and enter u_i with -d_i, so they push outwards
exactly when -d_i e_i u_i > 0: the test needs no gain, so a law whose K(t), beta(t) live in its
state (``robust_selftuning``) is undone exactly too. The thesis' laws (3.16)-(3.17) have no
anti-windup because its simulations apply no limits; a real aircraft's throttle saturates, and
without it the integrals wind up (measured on the c172p: throttle command 500 against a range
of 0.31 and a 6.7 m/s airspeed overshoot).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from risefly.controllers.dispatch import controller_step
from risefly.engine.kernel import _row, _row_at  # the engine's row products, inlined here too
from risefly.jit import loop


def anti_windup_fields(ctrl: Any) -> np.ndarray:
    """Offsets [D, int_e, Pi] of the controller's fields, or an empty array (no anti-windup)."""
    names_p = {f.name for f in ctrl.param_layout.fields}
    names_s = {f.name for f in ctrl.state_layout.fields}
    if "D" not in names_p or not {"int_e", "Pi"} <= names_s:
        return np.zeros(0, dtype=np.int64)
    dims = ctrl.dims()
    return np.array(
        [
            ctrl.param_layout.offset("D", dims),
            ctrl.state_layout.offset("int_e", dims),
            ctrl.state_layout.offset("Pi", dims),
        ],
        dtype=np.int64,
    )


@loop
def flight_sample(
    tag,
    params,
    state,
    t,
    dt,
    y,
    xm,
    um_k,
    um_prev,
    Am,
    Bm,
    C,
    Ad,
    Bd,
    ref,
    xv,
    limits,
    anti_windup,
    u,
    u_app,
    ym,
    e,
    nxt,
    saved,
):
    """One sample, allocation-free.

    Fills ``ym``, ``e``, ``u`` (command) and ``u_app`` (applied), advances ``xm`` to t + dt (``nxt``
    is scratch) and the controller ``state``. ``anti_windup`` is :func:`anti_windup_fields`'s
    offsets (empty: none); ``saved`` is scratch of 2 m.
    """
    m = y.shape[0]
    n = xm.shape[0]
    q = um_k.shape[0]
    for i in range(m):
        ym[i] = _row(C, i, xm)
        e[i] = y[i] - ym[i]
    if ref.shape[0] == 3 * n:
        for i in range(n):
            ref[i] = xm[i]
            ref[n + i] = _row(Am, i, xm) + _row(Bm, i, um_k)
        for i in range(n):
            acc = _row_at(Am, i, ref, n)
            for j in range(q):
                acc += Bm[i, j] * (um_k[j] - um_prev[j]) / dt
            ref[2 * n + i] = acc
    aw = anti_windup.shape[0] == 3
    if aw:
        oi, op = anti_windup[1], anti_windup[2]
        for i in range(m):
            saved[i] = state[oi + i]
            saved[m + i] = state[op + i]
    controller_step(tag, params, state, t, dt, e, y, ym, ref, xv, u)
    for i in range(m):
        u_app[i] = min(max(u[i], -limits[i]), limits[i])
    if aw:
        od = anti_windup[0]
        for i in range(m):
            if u_app[i] != u[i] and -params[od + i] * e[i] * u[i] > 0.0:
                state[oi + i] = saved[i]
                state[op + i] = saved[m + i]
    for i in range(n):
        nxt[i] = _row(Ad, i, xm) + _row(Bd, i, um_k)
    for i in range(n):
        xm[i] = nxt[i]
