"""The compiled closed loop: controller every dt with zero-order hold, fixed-step plant integration.

Everything inside :func:`run_loop` is allocation-free after its prologue. The optional features
gust, actuator limits and RK4 are always passed and switched by runtime flags: one machine-code
specialisation per controller serves every plant and option set, so a study that mixes them
compiles each controller once (each specialisation costs seconds cold), and a switched-off feature
costs one predictable branch per step. Two features stay type-level (``None`` when off, pruned at
compile time): the additive disturbance, whose per-substep time test would cost every run about
14 % (measured), and the reference signals, fixed per controller.
u_m(t) arrives pre-sampled on the integration grid, so any user signal runs at compiled speed. The
plant state x, the reference state x_m and the gust distance d_g of (2.9) are integrated together.

Status codes returned: 0 finished, 1 a state left the finite/bounded region, 2 an input did.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from risefly.controllers.dispatch import controller_step
from risefly.controllers.layout import Field, Layout
from risefly.jit import kernel, loop
from risefly.metrics import BLOCK, fold_signal
from risefly.noise import noise_sample

#: One row of the record, per sample t_k: the only definition of its columns.
RECORD_ROW = Layout(
    "record_row",
    [
        Field("x", "n", "plant state"),
        Field("x_m", "n", "reference-model state"),
        Field("y", "m", "plant output C x (without the sensor noise the controller saw)"),
        Field("y_m", "m", "reference output"),
        Field("u", "m", "applied input (after the actuator limits)"),
        Field("u_cmd", "m", "commanded input (the controller's output)"),
    ],
    mutable=True,
)
# the work buffer of run_loop starts with one record row in this order, copied to R in one pass
assert [f.name for f in RECORD_ROW.fields] == ["x", "x_m", "y", "y_m", "u", "u_cmd"]


class LoopPlant(NamedTuple):
    """The plant as :func:`run_loop` reads it.

    ``nl`` = (state, of, function, coefficient) arrays of the nonlinear terms, ``gust`` = (vector,
    [enabled, U_ds, H, V0, onset, velocity_index, airspeed_offset]), ``sensor`` = (std, seed): the
    controller reads y + v, e + v with v of :mod:`risefly.noise` (all std 0 is off).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    nl: tuple
    gust: tuple
    sensor: tuple


class LoopReference(NamedTuple):
    """The reference model (3.1): u_m sampled on the integration grid from global row ``base``."""

    A_m: np.ndarray
    B_m: np.ndarray
    um_table: np.ndarray


class LoopLaw(NamedTuple):
    """The controller: its kind tag, parameters, state (copied in and back out), and whether it reads x_m''."""

    tag: tuple
    params: np.ndarray
    state: np.ndarray
    second: bool


class LoopSpan(NamedTuple):
    """Samples k0..k1 of a run whose last sample is k_last; u_m row r at ``um_table[r - base]``.

    ``every``: record every ``every``-th sample.
    """

    k0: int
    k1: int
    k_last: int
    base: int
    every: int


class LoopOptions(NamedTuple):
    """Integrator (``rk4``), dt, substeps, the divergence bound, ``limits`` = (enabled, saturation, rate), the span."""

    rk4: bool
    dt: float
    substeps: int
    bound: float
    limits: tuple
    span: LoopSpan


@kernel
def _row(M, i, v):
    """Row i of the matrix M times v."""
    acc = 0.0
    for j in range(M.shape[1]):
        acc += M[i, j] * v[j]
    return acc


@kernel
def _row_at(M, i, v, offset):
    """Row i of the matrix M times v[offset : offset + M.shape[1]]."""
    acc = 0.0
    for j in range(M.shape[1]):
        acc += M[i, j] * v[offset + j]
    return acc


@kernel  # inlined into the fast-math loop, whose flags it then takes anyway
def _row_of(M, i, table, r):
    """Row i of the matrix M times row r of ``table`` (no view is created)."""
    acc = 0.0
    for j in range(M.shape[1]):
        acc += M[i, j] * table[r, j]
    return acc


@kernel  # inlined into the fast-math loop, whose flags it then takes anyway
def _take(W, o, size):
    """The view W[o : o + size] and the next offset."""
    return W[o : o + size], o + size


@kernel  # inlined into the fast-math loop, whose flags it then takes anyway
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


@kernel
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
    # the gust's arrays are read on every path, not only inside the branch (see risefly.jit.held):
    # else the loop counts references to them at every sample
    gvec, gpar = gust
    U_ds, H, V0, onset = gpar[1], gpar[2], gpar[3], gpar[4]
    airspeed = gpar[6] + x[int(gpar[5])]
    shape = 0.0
    if gust_on and d_g >= 0.0 and d_g <= 2.0 * H:
        shape = U_ds / (2.0 * V0) * (1.0 - np.cos(np.pi * d_g / H))
    for i in range(n):
        dx[i] += shape * gvec[i]
    ddg = airspeed if gust_on and t >= onset else 0.0
    if dist is not None:
        dvec, dpar = dist
        if t >= dpar[0] and t < dpar[1]:
            for i in range(n):
                dx[i] += dvec[i]
    return ddg


#: Magnitude below which x and x_m are flushed to zero every 1024 samples: a stable reference state
#: with no command decays into subnormals within ~100 s, and subnormal arithmetic is ~100x slower on
#: x86 (measured: a 1000 s Osprey run cost 3x per simulated second of a 10 s run). 1e-250 leaves a
#: mode decaying by less than 13 % per sample over 1024 samples before the subnormal range; a faster
#: one crosses that range within a few hundred samples. Checking every sample cost 6 % (measured).
TINY = 1e-250

#: Streaming accumulators per run (:func:`run_loop`'s ``stream``), in units of m (outputs = inputs).
STREAM = Layout(
    "stream",
    [
        Field("e_mean", "m", "mean of e"),
        Field("e_m2", "m", "sum of squared deviations of e from its mean"),
        Field("e_sq", "m", "sum of e^2"),
        Field("ym_sq", "m", "sum of y_m^2"),
        Field("u_mean", "m", "mean of u"),
        Field("u_m2", "m", "sum of squared deviations of u from its mean"),
        Field("u_sq", "m", "sum of u^2"),
        Field("See", "m*m", "sum of e e^T (J for any Q afterwards)"),
        Field("Suu", "m*m", "sum of u u^T (J for any R afterwards)"),
    ],
    mutable=True,
)
_stream_at = STREAM.index_function()


@kernel
def _flush_tiny(v):
    """Set entries below TINY in magnitude to zero (see :data:`TINY`)."""
    for i in range(v.shape[0]):
        v[i] = 0.0 if abs(v[i]) < TINY else v[i]


@kernel
def _keep(stream, slot, col, k, e, ym, u):
    """Keep sample k for the streamed metrics: e in ring column ``slot``, e, u and y_m in block column ``col``.

    ``stream`` = (acc, ring_t, ring_e, block, dt): :data:`STREAM` accumulators, the time and e of
    the last ``ring_e.shape[1]`` samples (the steady-state window), and e, u, y_m (rows) of the
    samples not yet folded in.
    """
    acc, ring_t, ring_e, block, dt = stream
    m = e.shape[0]
    ring_t[slot] = k * dt
    for i in range(m):
        ring_e[i, slot] = e[i]
        block[i, col] = e[i]
        block[m + i, col] = u[i]
        block[2 * m + i, col] = ym[i]


@kernel
def _fold(stream, nb, count):
    """Fold the ``nb`` kept samples (block columns 0..nb-1) into the accumulators.

    ``count``: the samples folded in after this one, these included. The block starts at column
    0 and is indexed by loop counters only: an offset in the index would keep numba's
    negative-index test per element, and the sums would not vectorise (measured).
    """
    acc, ring_t, ring_e, block, dt = stream
    m = ring_e.shape[0]
    S = _stream_at(acc, m)
    for i in range(m):
        fold_signal(acc, S.e_mean + i, S.e_m2 + i, S.e_sq + i, block, i, nb, count)
        fold_signal(acc, S.u_mean + i, S.u_m2 + i, S.u_sq + i, block, m + i, nb, count)
        sq = 0.0
        for r in range(nb):
            sq += block[2 * m + i, r] * block[2 * m + i, r]
        acc[S.ym_sq + i] += sq
        for j in range(m):
            see = 0.0
            suu = 0.0
            for r in range(nb):
                see += block[i, r] * block[j, r]
                suu += block[m + i, r] * block[m + j, r]
            acc[S.See + i * m + j] += see
            acc[S.Suu + i * m + j] += suu


@loop
def run_loop(plant, dist, reference, controller, signals, options, R, stream, carry):
    """Run samples k0..k1 of the closed loop, recording into ``R`` and/or streaming metrics.

    Arguments are grouped as :func:`_derivative`'s:

    - ``plant`` a :class:`LoopPlant` (a runtime switch: all sensor std 0 is off); record, metrics
      and bounds use the true y;
    - ``dist`` None or (vector, [start, stop]) (type-level: None is pruned at compile time);
    - ``reference`` a :class:`LoopReference`;
    - ``controller`` a :class:`LoopLaw`: the state is copied into the work buffer and back on
      return; ``second``: the kernel reads x_m'';
    - ``signals`` None, or an array (a type-level flag; its contents are not used): then the
      controller gets the reference signals [x_m, x_m', x_m''] (x_m'' = A_m x_m' + B_m u_m', u_m'
      by backward difference of the samples, 0 at t = 0; computed only when ``second``, else left
      0) and the plant state x (the robust controller reads neither);
    - ``options`` a :class:`LoopOptions`, its ``span`` a :class:`LoopSpan`.
      ``rk4`` False: Euler reads u_m at t_k + s h (``substeps`` rows of ``um_table`` per sample);
      True: RK4 reads t_k + j h / 2 (``2 substeps`` rows per sample); h = dt / substeps;
    - ``R`` the record: row k // every is :data:`RECORD_ROW` at t_k = k dt for k a multiple of
      ``every`` (one buffer written sequentially: separate record arrays share page offsets and
      stall on 4K aliasing); no rows, no record;
    - ``stream`` None (type-level) or (acc, ring_t, ring_e, block, dt) (:func:`_keep`): the loop
      keeps e, u and y_m per sample and folds them into the :data:`STREAM` accumulators every
      :data:`BLOCK` samples and on return (:func:`_fold`); a store per signal is what a sample
      costs, and the block sums vectorise. Sample k sits in ring column k % ring_e.shape[1];
    - ``carry`` = [x (n), x_m (n), u (m), d_g]: the loop's state, read at k0, written on return,
      so that a long run goes in chunks (u_m table and memory bounded) with the same bits.

    Returns
    -------
    (count, status, signal) : samples run so far (k + 1), status code, index of the offending signal.
    """
    A, B, C, nl, gust, sensor = plant
    Am, Bm, um_table = reference
    kind, cparams, cstate, second = controller
    rk4, dt, substeps, bound, limits, span = options
    k0, k1, k_last, base, every = span
    m = C.shape[0]
    n = A.shape[0]
    recording = R.shape[0] > 0
    q = Bm.shape[1]
    # Everything the loop writes per sample lives in one work buffer (the controller state copied
    # in, and back out on return): separately allocated arrays land at heap offsets that differ
    # from process to process, and a load from an address a multiple of 4 KiB away from a pending
    # store stalls ("4K aliasing"). That made run times bimodal per process (1.3 or 2.5 ms);
    # inside one buffer it cannot happen
    # (4 KiB for the adaptive controller on the Osprey, its largest state).
    ns = cstate.shape[0]
    W = np.zeros(15 * n + 7 * m + q + ns)
    x, o = _take(W, 0, n)  # W[:rw] is the record row (RECORD_ROW): x, x_m, y, y_m, u, u_cmd
    xm, o = _take(W, o, n)
    y, o = _take(W, o, m)
    ym, o = _take(W, o, m)
    u, o = _take(W, o, m)
    ucmd, o = _take(W, o, m)
    rw = o
    xt, o = _take(W, o, n)
    xmt, o = _take(W, o, n)
    k1_, o = _take(W, o, n)
    k2, o = _take(W, o, n)
    k3, o = _take(W, o, n)
    k4, o = _take(W, o, n)
    m1, o = _take(W, o, n)
    m2, o = _take(W, o, n)
    m3, o = _take(W, o, n)
    m4, o = _take(W, o, n)
    sig, o = _take(W, o, 3 * n)
    e, o = _take(W, o, m)
    yn, o = _take(W, o, m)  # y and e as the noisy sensor gives them to the controller
    en, o = _take(W, o, m)
    um_dot, o = _take(W, o, q)
    cs, o = _take(W, o, ns)
    # element loops, not slice assignments: a slice assignment compiles numba's shape-mismatch
    # error message, string formatting included (seconds of compile time)
    for i in range(n):
        x[i] = carry[i]
        xm[i] = carry[n + i]
    for i in range(m):
        u[i] = carry[2 * n + i]
    d_g = carry[2 * n + m]
    for i in range(ns):
        cs[i] = cstate[i]
    nothing = np.empty(0)
    inv_dt = 1.0 / dt
    h = dt / substeps
    per = 2 * substeps if rk4 else substeps
    gust_on = gust[1][0] != 0.0
    lim_on, u_sat, u_rate = limits
    noise_std, noise_seed = sensor
    noisy = False
    for i in range(m):
        noisy = noisy or noise_std[i] != 0.0
    cy = yn if noisy else y  # what the controller reads
    ce = en if noisy else e
    xm_dot = sig[n : 2 * n]
    plant_f = (A, B, nl, gust, gust_on)
    reference_f = (Am, Bm, um_table)  # built once: a tuple built per sample costs refcount traffic
    hh = 0.5 * h
    # typed bool, as ``reuse`` is: a literal False would compile a second _derivative
    fresh = bool(False)  # noqa: UP018
    status = 0
    signal = -1
    next_rec = ((k0 + every - 1) // every) * every  # the first recorded sample of this chunk
    row = next_rec // every  # its record row, then counted: k // every per sample cost an integer division
    ring_n = 1 if stream is None else stream[2].shape[1]
    slot = k0 % ring_n  # ring column of sample k, counted
    pending = 0  # samples kept but not yet folded
    k = k0
    while k <= k1:
        t = k * dt
        for i in range(m):
            y[i] = _row(C, i, x)
            ym[i] = _row(C, i, xm)
            e[i] = y[i] - ym[i]
        if noisy:
            for i in range(m):
                yn[i] = y[i] + noise_sample(noise_seed, k, i, m, noise_std[i])
                en[i] = yn[i] - ym[i]
        if signals is not None:
            r0 = k * per - base
            rp = (k - 1) * per - base if k > 0 else r0
            for i in range(n):
                sig[i] = xm[i]
                sig[n + i] = _row(Am, i, xm) + _row_of(Bm, i, um_table, r0)
            if second:  # x_m'' only for the controllers that read it
                for j in range(q):
                    um_dot[j] = (um_table[r0, j] - um_table[rp, j]) * inv_dt
                for i in range(n):
                    sig[2 * n + i] = _row_at(Am, i, sig, n) + _row(Bm, i, um_dot)
            controller_step(kind, cparams, cs, t, dt, ce, cy, ym, sig, x, ucmd)
        else:
            controller_step(kind, cparams, cs, t, dt, ce, cy, ym, nothing, nothing, ucmd)
        if lim_on:
            for i in range(m):
                du = min(max(ucmd[i] - u[i], -u_rate[i] * dt), u_rate[i] * dt)
                u[i] = min(max(u[i] + du, -u_sat[i]), u_sat[i])
        else:
            for i in range(m):
                u[i] = ucmd[i]
        if recording and k == next_rec:  # a counter, not k % every: an integer division per sample cost 4 %
            for i in range(rw):  # one contiguous pass from the buffer's head: six pointer streams spilled
                R[row, i] = W[i]
            row += 1
            next_rec += every
        if stream is not None:
            _keep(stream, slot, pending, k, e, ym, u)
            pending += 1
            if pending == BLOCK or slot == ring_n - 1:  # a block never wraps around the ring
                _fold(stream, pending, k + 1)
                pending = 0
            slot = 0 if slot == ring_n - 1 else slot + 1
        for i in range(m):
            if status == 0 and not (abs(ucmd[i]) <= bound):
                status, signal = 2, i
        if status != 0 or k == k_last:
            break
        for s in range(substeps):
            ts = t + s * h
            # the first stage at (t_k, x_m(t_k)) is the x_m' just computed for the controller
            reuse = s == 0 and signals is not None  # this order types as bool
            if not rk4:
                r = k * per + s - base
                g1 = _derivative(x, xm, d_g, u, r, ts, plant_f, reference_f, dist, k1_, m1, reuse, xm_dot)
                for i in range(n):
                    x[i] += h * k1_[i]
                    xm[i] += h * m1[i]
                d_g += h * g1
            else:
                r = k * per + 2 * s - base
                g1 = _derivative(x, xm, d_g, u, r, ts, plant_f, reference_f, dist, k1_, m1, reuse, xm_dot)
                for i in range(n):
                    xt[i] = x[i] + hh * k1_[i]
                    xmt[i] = xm[i] + hh * m1[i]
                g2 = _derivative(
                    xt, xmt, d_g + hh * g1, u, r + 1, ts + hh, plant_f, reference_f, dist, k2, m2, fresh, xm_dot
                )
                for i in range(n):
                    xt[i] = x[i] + hh * k2[i]
                    xmt[i] = xm[i] + hh * m2[i]
                g3 = _derivative(
                    xt, xmt, d_g + hh * g2, u, r + 1, ts + hh, plant_f, reference_f, dist, k3, m3, fresh, xm_dot
                )
                for i in range(n):
                    xt[i] = x[i] + h * k3[i]
                    xmt[i] = xm[i] + h * m3[i]
                g4 = _derivative(
                    xt, xmt, d_g + h * g3, u, r + 2, ts + h, plant_f, reference_f, dist, k4, m4, fresh, xm_dot
                )
                for i in range(n):
                    x[i] += h / 6.0 * (k1_[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                    xm[i] += h / 6.0 * (m1[i] + 2.0 * m2[i] + 2.0 * m3[i] + m4[i])
                d_g += h / 6.0 * (g1 + 2.0 * g2 + 2.0 * g3 + g4)
        if (k & 1023) == 0:  # what would become subnormal, to zero (see TINY)
            _flush_tiny(x)
            _flush_tiny(xm)
        for i in range(n):
            if status == 0 and not (abs(x[i]) <= bound):
                status, signal = 1, i
        if status != 0:
            break
        k += 1
    count = min(k, k1) + 1
    if stream is not None and pending > 0:
        _fold(stream, pending, count)
    for i in range(n):
        carry[i] = x[i]
        carry[n + i] = xm[i]
    for i in range(m):
        carry[2 * n + i] = u[i]
    carry[2 * n + m] = d_g
    for i in range(ns):
        cstate[i] = cs[i]
    return count, status, signal
