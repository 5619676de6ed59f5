"""The compiled closed loop: controller every dt with zero-order hold, fixed-step plant integration.

Everything inside :func:`run_loop` is allocation-free after its prologue. The optional features
gust, actuator limits and RK4 are always passed and switched by runtime flags: one machine-code
specialisation per controller serves every plant and option set, so a study that mixes them
compiles each controller once (each specialisation costs 7-16 s cold), and a switched-off feature
costs one predictable branch per step. Two features stay type-level (``None`` when off, pruned at
compile time): the additive disturbance, whose per-substep time test would cost every run about
6 % (measured), and the reference signals, fixed per controller.
u_m(t) arrives pre-sampled on the integration grid, so any user signal runs at compiled speed. The
plant state x, the reference state x_m and the gust distance d_g of (2.9) are integrated together.

Status codes returned: 0 finished, 1 a state left the finite/bounded region, 2 an input did.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from risefly.controllers.dispatch import controller_step
from risefly.controllers.layout import Field, Layout
from risefly.jit import FAST

#: One row of the record, per sample t_k: the only definition of its columns.
RECORD_ROW = Layout(
    "record_row",
    [
        Field("x", "n", "plant state"),
        Field("x_m", "n", "reference-model state"),
        Field("y", "m", "measured output"),
        Field("y_m", "m", "reference output"),
        Field("u", "m", "applied input (after the actuator limits)"),
        Field("u_cmd", "m", "commanded input (the controller's output)"),
    ],
    mutable=True,
)
_record_offsets = RECORD_ROW.offsets_function()


@njit(cache=True, nogil=True, error_model="numpy", inline="always", fastmath=FAST)
def _row(M, i, v):
    """Row i of the matrix M times v."""
    acc = 0.0
    for j in range(M.shape[1]):
        acc += M[i, j] * v[j]
    return acc


@njit(cache=True, nogil=True, error_model="numpy", inline="always", fastmath=FAST)
def _row_at(M, i, v, offset):
    """Row i of the matrix M times v[offset : offset + M.shape[1]]."""
    acc = 0.0
    for j in range(M.shape[1]):
        acc += M[i, j] * v[offset + j]
    return acc


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _row_of(M, i, table, r):
    """Row i of the matrix M times row r of ``table`` (no view is created)."""
    acc = 0.0
    for j in range(M.shape[1]):
        acc += M[i, j] * table[r, j]
    return acc


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _take(W, o, size):
    """The view W[o : o + size] and the next offset."""
    return W[o : o + size], o + size


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _nl(code, v):
    if code == 1:
        return np.sin(v)
    if code == 2:
        return np.cos(v)
    if code == 3:
        return np.tanh(v)
    if code == 4:
        return v * v
    if code == 5:
        return v * v * v
    return v


@njit(cache=True, nogil=True, error_model="numpy", inline="always", fastmath=FAST)
def _derivative(x, xm, d_g, u, row, t, plant, reference, dist, dx, dxm, given, xm_dot):
    """Dx = A x + f(x, t) + B u + d(t), dxm = A_m x_m + B_m u_m; returns d_g' (airspeed after onset).

    ``plant`` is (A, B, nl, gust, gust_on), ``gust`` (vector, [enabled, U_ds, H, V0, onset,
    velocity_index, airspeed_offset]) and ``gust_on`` its flag, read once per run by the caller;
    ``reference`` is (A_m, B_m, um_table), u_m read from row ``row``; ``dist`` is None or
    (vector, [start, stop]) (a separate argument: its None is pruned at compile time).
    ``given``: dxm is ``xm_dot`` (x_m' the controller's signals already hold at t_k).
    """
    A, B, nl, gust, gust_on = plant
    Am, Bm, um = reference
    n = x.shape[0]
    for i in range(n):
        dx[i] = _row(A, i, x) + _row(B, i, u)
        dxm[i] = xm_dot[i] if given else _row(Am, i, xm) + _row_of(Bm, i, um, row)
    nl_state, nl_of, nl_fun, nl_coef = nl
    for k in range(nl_coef.shape[0]):
        dx[nl_state[k]] += nl_coef[k] * _nl(nl_fun[k], x[nl_of[k]])
    ddg = 0.0
    gvec, gpar = gust
    if gust_on:
        H = gpar[2]
        if d_g >= 0.0 and d_g <= 2.0 * H:
            shape = gpar[1] / (2.0 * gpar[3]) * (1.0 - np.cos(np.pi * d_g / H))
            for i in range(n):
                dx[i] += shape * gvec[i]
        if t >= gpar[4]:
            ddg = gpar[6] + x[int(gpar[5])]
    if dist is not None:
        dvec, dpar = dist
        if t >= dpar[0] and t < dpar[1]:
            for i in range(n):
                dx[i] += dvec[i]
    return ddg


@njit(cache=True, nogil=True, error_model="numpy", fastmath=FAST)
def run_loop(plant, dist, reference, controller, signals, options, R):
    """Run the closed loop for ``R.shape[0] - 1`` samples, filling the preallocated record ``R``.

    Arguments are grouped as :func:`_derivative`'s:

    - ``plant`` = (A, B, C, nl, gust, x0), ``nl`` = (state, of, function, coefficient) arrays,
      ``gust`` = (vector, [enabled, U_ds, H, V0, onset, velocity_index, airspeed_offset]);
    - ``dist`` None or (vector, [start, stop]) (type-level: None is pruned at compile time);
    - ``reference`` = (A_m, B_m, um_table, x_m0);
    - ``controller`` = (kind tag, params, state, second): the state is copied into the work
      buffer and back on return; ``second``: the kernel reads x_m'';
    - ``signals`` None, or an array (a type-level flag; its contents are not used): then the
      controller gets the reference signals [x_m, x_m', x_m''] (x_m'' = A_m x_m' + B_m u_m', u_m'
      by backward difference of the samples, 0 at t = 0; computed only when ``second``, else left
      0) and the plant state x (the robust controller reads neither);
    - ``options`` = (rk4, dt, substeps, bound, limits), ``limits`` = (enabled, saturation, rate).
      ``rk4`` False: Euler reads u_m at t_k + s h (``substeps`` rows of ``um_table`` per sample);
      True: RK4 reads t_k + j h / 2 (``2 substeps`` rows per sample); h = dt / substeps.

    Row k of ``R`` is :data:`RECORD_ROW` at t_k = k dt: one buffer written sequentially
    (separate record arrays share page offsets and stall on 4K aliasing).

    Returns
    -------
    (count, status, signal) : samples recorded, status code, index of the offending signal.
    """
    A, B, C, nl, gust, x0 = plant
    Am, Bm, um_table, xm0 = reference
    kind, cparams, cstate, second = controller
    rk4, dt, substeps, bound, limits = options
    n = x0.shape[0]
    m = C.shape[0]
    n_steps = R.shape[0] - 1
    rx, rxm, ry, rym, ru, rucmd = _record_offsets(n, m)
    q = Bm.shape[1]
    # Everything the loop writes per sample lives in one work buffer (the controller state copied
    # in, and back out on return): separately allocated arrays land at heap offsets that differ
    # from process to process, and a load from an address a multiple of 4 KiB away from a pending
    # store stalls ("4K aliasing"). That made run times bimodal per process (1.3 or 2.5 ms);
    # inside one buffer it cannot happen
    # (4 KiB for the adaptive controller on the Osprey, its largest state).
    ns = cstate.shape[0]
    W = np.zeros(15 * n + 5 * m + q + ns)
    x, o = _take(W, 0, n)
    xm, o = _take(W, o, n)
    xt, o = _take(W, o, n)
    xmt, o = _take(W, o, n)
    k1, o = _take(W, o, n)
    k2, o = _take(W, o, n)
    k3, o = _take(W, o, n)
    k4, o = _take(W, o, n)
    m1, o = _take(W, o, n)
    m2, o = _take(W, o, n)
    m3, o = _take(W, o, n)
    m4, o = _take(W, o, n)
    sig, o = _take(W, o, 3 * n)
    e, o = _take(W, o, m)
    y, o = _take(W, o, m)
    ym, o = _take(W, o, m)
    u, o = _take(W, o, m)
    ucmd, o = _take(W, o, m)
    um_dot, o = _take(W, o, q)
    cs, o = _take(W, o, ns)
    x[:] = x0
    xm[:] = xm0
    cs[:] = cstate
    d_g = 0.0
    nothing = np.empty(0)
    inv_dt = 1.0 / dt
    h = dt / substeps
    per = 2 * substeps if rk4 else substeps
    gust_on = gust[1][0] != 0.0
    lim_on, u_sat, u_rate = limits
    xm_dot = sig[n : 2 * n]
    plant_f = (A, B, nl, gust, gust_on)
    reference_f = (Am, Bm, um_table)
    hh = 0.5 * h
    for k in range(n_steps + 1):
        t = k * dt
        for i in range(m):
            y[i] = _row(C, i, x)
            ym[i] = _row(C, i, xm)
            e[i] = y[i] - ym[i]
        if signals is not None:
            r0 = k * per
            rp = (k - 1) * per if k > 0 else 0
            for i in range(n):
                sig[i] = xm[i]
                sig[n + i] = _row(Am, i, xm) + _row_of(Bm, i, um_table, r0)
            if second:  # x_m'' only for the controllers that read it
                for j in range(q):
                    um_dot[j] = (um_table[r0, j] - um_table[rp, j]) * inv_dt
                for i in range(n):
                    sig[2 * n + i] = _row_at(Am, i, sig, n) + _row(Bm, i, um_dot)
            controller_step(kind, cparams, cs, t, dt, e, y, ym, sig, x, ucmd)
        else:
            controller_step(kind, cparams, cs, t, dt, e, y, ym, nothing, nothing, ucmd)
        if lim_on:
            for i in range(m):
                du = min(max(ucmd[i] - u[i], -u_rate[i] * dt), u_rate[i] * dt)
                u[i] = min(max(u[i] + du, -u_sat[i]), u_sat[i])
        else:
            for i in range(m):
                u[i] = ucmd[i]
        for i in range(n):
            R[k, rx + i] = x[i]
            R[k, rxm + i] = xm[i]
        for i in range(m):
            R[k, ry + i] = y[i]
            R[k, rym + i] = ym[i]
            R[k, ru + i] = u[i]
            R[k, rucmd + i] = ucmd[i]
        for i in range(m):
            if not (abs(ucmd[i]) <= bound):
                cstate[:] = cs
                return k + 1, 2, i
        if k == n_steps:
            break
        for s in range(substeps):
            ts = t + s * h
            # the first stage at (t_k, x_m(t_k)) is the x_m' just computed for the controller
            reuse = signals is not None and s == 0
            if not rk4:
                g1 = _derivative(x, xm, d_g, u, k * per + s, ts, plant_f, reference_f, dist, k1, m1, reuse, xm_dot)
                for i in range(n):
                    x[i] += h * k1[i]
                    xm[i] += h * m1[i]
                d_g += h * g1
            else:
                r = k * per + 2 * s
                g1 = _derivative(x, xm, d_g, u, r, ts, plant_f, reference_f, dist, k1, m1, reuse, xm_dot)
                for i in range(n):
                    xt[i] = x[i] + hh * k1[i]
                    xmt[i] = xm[i] + hh * m1[i]
                g2 = _derivative(
                    xt, xmt, d_g + hh * g1, u, r + 1, ts + hh, plant_f, reference_f, dist, k2, m2, False, xm_dot
                )
                for i in range(n):
                    xt[i] = x[i] + hh * k2[i]
                    xmt[i] = xm[i] + hh * m2[i]
                g3 = _derivative(
                    xt, xmt, d_g + hh * g2, u, r + 1, ts + hh, plant_f, reference_f, dist, k3, m3, False, xm_dot
                )
                for i in range(n):
                    xt[i] = x[i] + h * k3[i]
                    xmt[i] = xm[i] + h * m3[i]
                g4 = _derivative(
                    xt, xmt, d_g + h * g3, u, r + 2, ts + h, plant_f, reference_f, dist, k4, m4, False, xm_dot
                )
                for i in range(n):
                    x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                    xm[i] += h / 6.0 * (m1[i] + 2.0 * m2[i] + 2.0 * m3[i] + m4[i])
                d_g += h / 6.0 * (g1 + 2.0 * g2 + 2.0 * g3 + g4)
        for i in range(n):
            if not (abs(x[i]) <= bound):
                cstate[:] = cs
                return k + 1, 1, i
    cstate[:] = cs
    return n_steps + 1, 0, -1
