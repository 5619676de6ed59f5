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

from typing import Any, NamedTuple

import numpy as np

from risefly.controllers.dispatch import controller_step
from risefly.engine.kernel import _row, _row_at  # the engine's row products, inlined here too
from risefly.jit import loop

#: the reference signals of the controllers that read them: [x_m, x_m', x_m''], n each
REF_SIGNALS = 3
#: where :func:`anti_windup_fields` puts the offset of each field it finds, and how many there are
AW_D, AW_INT_E, AW_PI = 0, 1, 2
AW_FIELDS = 3


def anti_windup_fields(ctrl: Any) -> np.ndarray:
    """Offsets [D, int_e, Pi] of the controller's fields, or an empty array (no anti-windup)."""
    names_p = {f.name for f in ctrl.param_layout.fields}
    names_s = {f.name for f in ctrl.state_layout.fields}
    if "D" not in names_p or not {"int_e", "Pi"} <= names_s:
        return np.zeros(0, dtype=np.int64)
    dims = ctrl.dims()
    out = np.zeros(AW_FIELDS, dtype=np.int64)
    out[AW_D] = ctrl.param_layout.offset("D", dims)
    out[AW_INT_E] = ctrl.state_layout.offset("int_e", dims)
    out[AW_PI] = ctrl.state_layout.offset("Pi", dims)
    return out


class Law(NamedTuple):
    """The controller of a flight sample (its tag is passed apart: only its numba type matters)."""

    params: np.ndarray  #: parameter vector (``Controller.params``)
    state: np.ndarray  #: state vector, advanced in place
    limits: np.ndarray  #: actuator range: the applied command is clipped to [-limits, limits]
    anti_windup: np.ndarray  #: :func:`anti_windup_fields`' offsets (empty: no anti-windup)


class RefModel(NamedTuple):
    """The reference model (3.1) as a flight sample steps it."""

    A: np.ndarray  #: A_m
    B: np.ndarray  #: B_m
    C: np.ndarray  #: the plant's output matrix: y_m = C x_m
    Ad: np.ndarray  #: exact ZOH step of (A_m, B_m) over dt (:func:`risefly.zoh.zoh`)
    Bd: np.ndarray


class SampleInputs(NamedTuple):
    """What one sample reads."""

    t: float  #: controller time [s]
    dt: float  #: sample period [s]
    y: np.ndarray  #: measurement
    um: np.ndarray  #: reference input u_m(t)
    um_prev: np.ndarray  #: u_m(t - dt) (u_m(0) at t = 0), for x_m''
    xv: np.ndarray  #: plant state deviation (read by the LQR oracle only; any array otherwise)


class SampleBuffers(NamedTuple):
    """What one sample writes: the reference model's state and signals, the outputs, scratch."""

    xm: np.ndarray  #: reference model state, advanced to t + dt
    ref: np.ndarray  #: [x_m, x_m', x_m''] (3 n) for the controllers that read them, else empty
    u: np.ndarray  #: the controller's command
    u_app: np.ndarray  #: the command applied (clipped to the limits)
    ym: np.ndarray  #: y_m = C x_m
    e: np.ndarray  #: y - y_m
    nxt: np.ndarray  #: scratch of n
    saved: np.ndarray  #: scratch of 2 m (anti-windup)


@loop
def flight_sample(tag, law, model, inputs, out):
    """One sample, allocation-free.

    ``law`` is a :class:`Law`, ``model`` a :class:`RefModel`, ``inputs`` :class:`SampleInputs` and
    ``out`` :class:`SampleBuffers`. Fills ``out.ym``, ``out.e``, ``out.u`` (command) and
    ``out.u_app`` (applied), advances ``out.xm`` to t + dt and the controller's state.
    """
    params, state, limits, anti_windup = law.params, law.state, law.limits, law.anti_windup
    Am, Bm, C, Ad, Bd = model.A, model.B, model.C, model.Ad, model.Bd
    t, dt, y, um_k, um_prev, xv = inputs.t, inputs.dt, inputs.y, inputs.um, inputs.um_prev, inputs.xv
    xm, ref, u, u_app, ym, e = out.xm, out.ref, out.u, out.u_app, out.ym, out.e
    nxt, saved = out.nxt, out.saved
    m = y.shape[0]
    n = xm.shape[0]
    q = um_k.shape[0]
    for i in range(m):
        ym[i] = _row(C, i, xm)
        e[i] = y[i] - ym[i]
    if ref.shape[0] == REF_SIGNALS * n:
        for i in range(n):
            ref[i] = xm[i]
            ref[n + i] = _row(Am, i, xm) + _row(Bm, i, um_k)
        for i in range(n):
            acc = _row_at(Am, i, ref, n)
            for j in range(q):
                acc += Bm[i, j] * (um_k[j] - um_prev[j]) / dt
            ref[2 * n + i] = acc
    aw = anti_windup.shape[0] == AW_FIELDS
    if aw:
        oi, op = anti_windup[AW_INT_E], anti_windup[AW_PI]
        for i in range(m):
            saved[i] = state[oi + i]
            saved[m + i] = state[op + i]
    controller_step(tag, params, state, t, dt, e, y, ym, ref, xv, u)
    for i in range(m):
        u_app[i] = min(max(u[i], -limits[i]), limits[i])
    if aw:
        od = anti_windup[AW_D]
        for i in range(m):
            if u_app[i] != u[i] and -params[od + i] * e[i] * u[i] > 0.0:
                state[oi + i] = saved[i]
                state[op + i] = saved[m + i]
    for i in range(n):
        nxt[i] = _row(Ad, i, xm) + _row(Bd, i, um_k)
    for i in range(n):
        xm[i] = nxt[i]
