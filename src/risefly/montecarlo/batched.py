"""The batched engine: many closed-loop runs in one compiled call, metrics reduced in the loop.

Each run has its own plant matrices A, B, initial state, gust, actuator bias (an additive x'
term B b) and controller parameters and state; the reference model is the same for every run, so
its trajectory y_m(t_k) and signals [x_m, x_m', x_m''] are computed once per batch by the
single-run engine itself (bit for bit the values every single run sees). Runs are laid out as a
structure of arrays, ``lanes`` runs per group on the innermost index, so the plant arithmetic of a
group is one SIMD loop per matrix entry; only the non-zero entries of A and B (the union over the
batch: block-diagonal or sparse plants cost what they hold) are multiplied. Every control law runs
across lanes by the lanes generated from its kernel (:mod:`risefly.montecarlo.lanegen`: the
kernel's expressions in the kernel's order, the lane loop innermost), each law with machine code of
its own.

Nothing is recorded per step: the kernel accumulates, per run, the means and squared deviations
of e and u by Welford's update (as the single-run engine streams them), the sum of |e| over the
steady-state window and max |u|, from which :meth:`risefly.montecarlo.sweep.Sweep.finish` forms
the metrics of :func:`risefly.metrics.compute_metrics` (RMS (7.2)-(7.3), standard deviation
(7.4)-(7.5) with 1/n, steady-state error, MSE, J (4.7)-(4.8); the mean of c^2 is M2/n + mean^2).
Per run, memory is O(1) in the horizon; the shared reference table is O(horizon), once per batch.

The sampled-data semantics are those of :func:`risefly.engine.kernel.run_loop`: controller at
t_k = k dt on y(t_k), zero-order hold, Euler or RK4 with substeps, actuator rate and saturation
limits, divergence when |u_cmd| or |x| leaves the bound (the run's sums then cover the samples up
to and including the failing one, as the single-run record does).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.extending import overload

from risefly.controllers.dispatch import tag_kind
from risefly.controllers.registry import controller_of_kind
from risefly.engine.kernel import (
    RECORD_ROW,
    LoopLaw,
    LoopOptions,
    LoopPlant,
    LoopReference,
    LoopSpan,
    _nl,
    _row,
    _row_at,
    _row_of,
    run_loop,
)
from risefly.jit import FAST, exact_helper, held, kernel, lane, loop, wide_vectors
from risefly.montecarlo.lanegen import LANES, lanes_for
from risefly.noise import noise_sample

# raw sums per run: mean e, M2e, Stail, mean u, M2u, maxu (m each), samples, status, index
RAW_FIXED = 3

#: Columns of the gust parameters that are the plant's gust shape, equal in every run of a batch
#: (enabled, H, V0, the airspeed's state, its offset); U_ds (1) and the onset (4) may differ.
GUST_SHAPE = (0, 2, 3, 5, 6)


def raw_width(m: int) -> int:
    """Columns of the raw per-run output of :func:`run_batch`."""
    return 6 * m + RAW_FIXED


@lane
def _sin_poly(x, shift):
    """sin(x) (shift 0) or cos(x) = sin(x + pi/2) (shift 1) without a libm call, so a loop of it vectorises.

    x = k pi/2 + r with a three-part pi/2 (Cody-Waite), |r| <= pi/4; Taylor series of sin r to
    r^17 and of cos r to r^18 (truncation < 1e-19 on |r| <= pi/4); the quadrant k mod 4 picks
    +-sin r or +-cos r. Agrees with libm to about 1 ulp for |x| < 1e5 (every attitude angle); the
    1e-12 agreement of whole runs with the single-run engine is tested.
    """
    k = np.rint(x * 0.6366197723675814)
    r = ((x - k * 1.5707963267341256) - k * 6.077100506303966e-11) - k * 2.0222662487959506e-21
    z = r * r
    # Horner in z: sin r = r (1 - z/3! + z^2/5! - ... + z^8/17!), cos r = 1 - z/2! + ... - z^9/18!
    ps = 1.0 / 355687428096000.0
    ps = ps * z - 1.0 / 1307674368000.0
    ps = ps * z + 1.0 / 6227020800.0
    ps = ps * z - 1.0 / 39916800.0
    ps = ps * z + 1.0 / 362880.0
    ps = ps * z - 1.0 / 5040.0
    ps = ps * z + 1.0 / 120.0
    ps = ps * z - 1.0 / 6.0
    s = r + r * z * ps
    pc = -1.0 / 6402373705728000.0
    pc = pc * z + 1.0 / 20922789888000.0
    pc = pc * z - 1.0 / 87178291200.0
    pc = pc * z + 1.0 / 479001600.0
    pc = pc * z - 1.0 / 3628800.0
    pc = pc * z + 1.0 / 40320.0
    pc = pc * z - 1.0 / 720.0
    pc = pc * z + 1.0 / 24.0
    c = 1.0 - 0.5 * z + z * z * pc
    # the quadrant in floating point (k is an integer in a double): selects between vectors,
    # where an integer quadrant made the lane loop scalar (3.5x slower a call, measured)
    q = k + shift
    q4 = q - 4.0 * np.floor(q * 0.25)
    v = c if (q4 == 1.0 or q4 == 3.0) else s
    return -v if q4 >= 2.0 else v


@kernel
def _plant_derivative(xs, dg, u, ts, Av, Ar, Ac, Bv, Br, Bc, nl, gvec, gp, gust_any, dv, dwin, dx, ddg, L, sh):
    """Dx = A x + B u + f(x) + gust + bias for every lane; ddg = d_g' (all arrays (., L); ``sh`` scratch).

    A kernel, inlined at its five call sites: called, it cost the reference counting of its array
    arguments at every stage of every sample (4 % of a robust Osprey batch, measured).
    """
    wide_vectors()  # vectorised before it is inlined: its lane loops ask for wide vectors themselves
    n = xs.shape[0]
    for i in range(n):
        for ll in range(L):
            dx[i, ll] = 0.0
    for k in range(Av.shape[0]):
        r = Ar[k]
        c = Ac[k]
        for ll in range(L):
            dx[r, ll] += Av[k, ll] * xs[c, ll]
    for k in range(Bv.shape[0]):
        r = Br[k]
        c = Bc[k]
        for ll in range(L):
            dx[r, ll] += Bv[k, ll] * u[c, ll]
    nl_state, nl_of, nl_fun, nl_coef = nl
    for k in range(nl_coef.shape[0]):
        s = nl_state[k]
        o = nl_of[k]
        f = nl_fun[k]
        cf = nl_coef[k]
        if f == 1 or f == 2:  # sin, cos: a polynomial the lane loop vectorises (libm's is a scalar call)
            for ll in range(L):
                dx[s, ll] += cf * _sin_poly(xs[o, ll], f - 1)
        else:
            for ll in range(L):
                dx[s, ll] += cf * _nl(f, xs[o, ll])
    for ll in range(L):
        ddg[ll] = 0.0
    if gust_any:
        # the gust's shape (on, H, V0, the airspeed's state and offset) is the plant's, the same in
        # every run (GUST_SHAPE); U_ds and the onset are per run. The shape across lanes with the
        # cos polynomial, while any lane is inside the gust: 12 % of a robust Osprey batch against
        # libm's cos lane by lane in a branch (measured)
        H = gp[2, 0]
        V0 = gp[3, 0]
        vi = int(gp[5, 0])
        offset = gp[6, 0]
        n_in = 0
        for ll in range(L):
            n_in += 1 if dg[ll] >= 0.0 and dg[ll] <= 2.0 * H else 0
        if n_in > 0:
            for ll in range(L):
                d = dg[ll]
                shape = gp[1, ll] / (2.0 * V0) * (1.0 - _sin_poly(np.pi * d / H, 1))
                sh[ll] = shape if d >= 0.0 and d <= 2.0 * H else 0.0
            for i in range(n):
                gi = gvec[i]
                for ll in range(L):
                    dx[i, ll] += sh[ll] * gi
        for ll in range(L):
            ddg[ll] = offset + xs[vi, ll] if ts >= gp[4, ll] else 0.0
    if dwin[2] != 0.0 and ts >= dwin[0] and ts < dwin[1]:
        for i in range(n):
            for ll in range(L):
                dx[i, ll] += dv[i, ll]
    # read above in branches: read on every path (risefly.jit.held), no reference counting per call
    held(xs)
    held(dg)
    held(gvec)
    held(gp)
    held(dv)
    held(dwin)
    held(sh)


def lane_step(tag, params, state, t, dt, e, y, ym, ref, x, u, scr):  # noqa: D103 (see the overload)
    raise NotImplementedError("lane_step runs inside compiled code")


@overload(lane_step, inline="always", fastmath=FAST)
def _lane_step(tag, params, state, t, dt, e, y, ym, ref, x, u, scr):
    """The generated lanes (:mod:`risefly.montecarlo.lanegen`) of the law ``tag`` names, picked at typing time.

    Each law has machine code of its own: one ``run_batch`` shared by every law through a switch
    ran the robust law at a quarter of its own speed (measured; see the performance page).
    """
    fn = lanes_for(controller_of_kind(tag_kind(tag))).function

    def impl(tag, params, state, t, dt, e, y, ym, ref, x, u, scr):
        fn(params, state, t, dt, e, y, ym, ref, x, u, scr)

    return impl


class BatchPlant(NamedTuple):
    """The plants of a batch, per run and shared.

    Per run r: ``Avals[r]`` the entries of A at (Ar, Ac), ``Bvals[r]`` of B at (Br, Bc),
    ``gpar[r]`` the gust parameters ([enabled, U_ds, H, V0, onset, velocity_index, airspeed_offset];
    the :data:`GUST_SHAPE` columns equal in every run),
    ``dvec[r]`` an additive x' term switched on for ``dwin[0] <= t < dwin[1]`` when ``dwin[2]``,
    ``nstd[r]``/``nseed[r]`` the sensor noise's standard deviations and seed (:mod:`risefly.noise`: the
    controller reads y + v, the sums use the true y), ``x0[r]``; shared: C, the nonlinear terms ``nl``
    and the gust direction ``gvec``.
    """

    Avals: np.ndarray
    Ar: np.ndarray
    Ac: np.ndarray
    Bvals: np.ndarray
    Br: np.ndarray
    Bc: np.ndarray
    C: np.ndarray
    nl: tuple
    gvec: np.ndarray
    gpar: np.ndarray
    dvec: np.ndarray
    dwin: np.ndarray
    nstd: np.ndarray
    nseed: np.ndarray
    x0: np.ndarray


class BatchLaw(NamedTuple):
    """The controller of a batch.

    Its tag (:func:`lane_step`), per-run parameters and initial states (rows), and the rows of
    scratch its lanes use (:attr:`risefly.montecarlo.lanegen.LaneModule.scratch_rows`).
    """

    tag: tuple
    params: np.ndarray
    state0: np.ndarray
    scratch_rows: int


class BatchOptions(NamedTuple):
    """The settings every run of a batch shares.

    The reference outputs ``ym_tab[k]`` and signals ``sig_tab[k]`` (empty rows when the law reads
    none), the actuator ``limits`` (on, saturation, rate), the integrator, ``dt``, substeps,
    samples, the divergence bound and ``k_tail``, the first sample of the steady-state window.
    """

    ym_tab: np.ndarray
    sig_tab: np.ndarray
    limits: tuple
    rk4: bool
    dt: float
    substeps: int
    n_steps: int
    bound: float
    k_tail: int


@loop
def run_batch(plant, law, options, out):
    """Run ``plant.x0.shape[0]`` closed loops; write each run's raw sums into ``out`` (runs, raw_width(m)).

    :class:`BatchPlant`, :class:`BatchLaw` and :class:`BatchOptions` say what each run has of its own
    and what is shared; J is formed afterwards from the means and squared deviations. The law runs
    across lanes by its generated lanes (:func:`lane_step`).
    """
    wide_vectors()  # the lane loops in 512-bit vectors where the machine has them (risefly.jit)
    Avals, Ar, Ac, Bvals, Br, Bc, C, nl, gvec, gpar, dvec, dwin, nstd, nseed, x0 = plant
    cparams = law.params
    cstate0 = law.state0
    ym_tab, sig_tab, limits, rk4, dt, substeps, n_steps, bound, k_tail = options
    R_ = x0.shape[0]
    n = x0.shape[1]
    m = C.shape[0]
    L = LANES  # a compile-time constant: the lane loops unroll into whole SIMD vectors
    n_params = cparams.shape[1]
    n_state = cstate0.shape[1]
    W = 6 * m
    lim_on, u_sat, u_rate = limits
    nA = Ar.shape[0]
    nB = Br.shape[0]
    gust_any = False
    for r in range(R_):
        if gpar[r, 0] != 0.0:
            gust_any = True
    # C as (output, state, value) triples: the Osprey's C picks one state per output
    cnz = 0
    for i in range(m):
        for j in range(n):
            if C[i, j] != 0.0:
                cnz += 1
    Ci = np.zeros(cnz, np.int64)
    Cj = np.zeros(cnz, np.int64)
    Cv = np.zeros(cnz)
    cnz = 0
    for i in range(m):
        for j in range(n):
            if C[i, j] != 0.0:
                Ci[cnz] = i
                Cj[cnz] = j
                Cv[cnz] = C[i, j]
                cnz += 1
    # group buffers, (., L) with lanes innermost
    x = np.zeros((n, L))
    xt = np.zeros((n, L))
    k1 = np.zeros((n, L))
    k2 = np.zeros((n, L))
    k3 = np.zeros((n, L))
    k4 = np.zeros((n, L))
    dg = np.zeros(L)
    dgt = np.zeros(L)
    g1 = np.zeros(L)
    g2 = np.zeros(L)
    g3 = np.zeros(L)
    g4 = np.zeros(L)
    u = np.zeros((m, L))
    uc = np.zeros((m, L))
    e = np.zeros((m, L))
    y = np.zeros((m, L))
    en = np.zeros((m, L))  # e and y as the noisy sensor gives them to the controller
    yn = np.zeros((m, L))
    sd = np.zeros((m, L))
    seeds = np.zeros(L, np.int64)
    Av = np.zeros((nA, L))
    Bv = np.zeros((nB, L))
    gp = np.zeros((7, L))
    dv = np.zeros((n, L))
    cpT = np.zeros((n_params, L))  # each run's controller vectors as a column, lanes innermost
    csT = np.zeros((n_state, L))
    acc = np.zeros((W, L))
    bad = np.zeros(L)
    sh = np.zeros(L)  # the gust's shape per lane
    active = np.zeros(L, dtype=np.bool_)
    scr = np.zeros((law.scratch_rows, L))  # the lanes' per-run scalars that outlive one lane loop
    h = dt / substeps
    hh = 0.5 * h
    for g0 in range(0, R_, L):
        nl_ = min(L, R_ - g0)
        for ll in range(L):
            r = g0 + min(ll, nl_ - 1)  # a partial group repeats its last run in the spare lanes
            for k in range(nA):
                Av[k, ll] = Avals[r, k]
            for k in range(nB):
                Bv[k, ll] = Bvals[r, k]
            for k in range(7):
                gp[k, ll] = gpar[r, k]
            for i in range(n):
                dv[i, ll] = dvec[r, i]
                x[i, ll] = x0[r, i]
            for i in range(m):
                sd[i, ll] = nstd[r, i]
            seeds[ll] = nseed[r]
            for k in range(n_params):
                cpT[k, ll] = cparams[r, k]
            for k in range(n_state):
                csT[k, ll] = cstate0[r, k]
            for i in range(m):
                u[i, ll] = 0.0
            for k in range(W):
                acc[k, ll] = 0.0
            dg[ll] = 0.0
            active[ll] = ll < nl_
        n_active = nl_
        noisy = False
        for i in range(m):
            for ll in range(L):
                noisy = noisy or sd[i, ll] != 0.0
        ce = en if noisy else e  # what the controllers read
        cy = yn if noisy else y
        for k in range(n_steps + 1):
            t = k * dt
            ym = ym_tab[k]
            for i in range(m):
                for ll in range(L):
                    y[i, ll] = 0.0
            for q in range(cnz):
                i = Ci[q]
                j = Cj[q]
                c = Cv[q]
                for ll in range(L):
                    y[i, ll] += c * x[j, ll]
            for i in range(m):
                for ll in range(L):
                    e[i, ll] = y[i, ll] - ym[i]
            if noisy:
                for i in range(m):
                    for ll in range(L):
                        yn[i, ll] = y[i, ll] + noise_sample(seeds[ll], k, i, m, sd[i, ll])
                        en[i, ll] = yn[i, ll] - ym[i]
            lane_step(law.tag, cpT, csT, t, dt, ce, cy, ym, sig_tab[k], x, uc, scr)
            inv = 1.0 / (k + 1.0)
            for ll in range(L):
                bad[ll] = 0.0
            for i in range(m):
                if lim_on:
                    lo_r = -u_rate[i] * dt
                    hi_r = u_rate[i] * dt
                    sat = u_sat[i]
                    for ll in range(L):
                        du = min(max(uc[i, ll] - u[i, ll], lo_r), hi_r)
                        u[i, ll] = min(max(u[i, ll] + du, -sat), sat)
                else:
                    for ll in range(L):
                        u[i, ll] = uc[i, ll]
                # Welford's update, not sums of c and c^2: E[c^2] - E[c]^2 cancels when |mean| >> std
                # (a trimmed thrust); the sums of c^2 and J follow from it, so it costs no time
                for ll in range(L):
                    ei = e[i, ll]
                    ui = u[i, ll]
                    d = ei - acc[i, ll]
                    acc[i, ll] += d * inv
                    acc[m + i, ll] += d * (ei - acc[i, ll])
                    d = ui - acc[3 * m + i, ll]
                    acc[3 * m + i, ll] += d * inv
                    acc[4 * m + i, ll] += d * (ui - acc[3 * m + i, ll])
                    acc[5 * m + i, ll] = max(acc[5 * m + i, ll], abs(ui))
                    bad[ll] += 0.0 if abs(uc[i, ll]) <= bound else 1.0
                if k >= k_tail:
                    for ll in range(L):
                        acc[2 * m + i, ll] += abs(e[i, ll])
            n_active -= _retire_failed(active, bad, uc, bound, out, g0, acc, k + 1, 2)
            if k == n_steps or n_active == 0:
                break
            for s in range(substeps):
                ts = t + s * h
                if not rk4:
                    _plant_derivative(
                        x, dg, u, ts, Av, Ar, Ac, Bv, Br, Bc, nl, gvec, gp, gust_any, dv, dwin, k1, g1, L, sh
                    )
                    for i in range(n):
                        for ll in range(L):
                            x[i, ll] += h * k1[i, ll]
                    for ll in range(L):
                        dg[ll] += h * g1[ll]
                else:
                    _plant_derivative(
                        x, dg, u, ts, Av, Ar, Ac, Bv, Br, Bc, nl, gvec, gp, gust_any, dv, dwin, k1, g1, L, sh
                    )
                    for i in range(n):
                        for ll in range(L):
                            xt[i, ll] = x[i, ll] + hh * k1[i, ll]
                    for ll in range(L):
                        dgt[ll] = dg[ll] + hh * g1[ll]
                    _plant_derivative(
                        xt, dgt, u, ts + hh, Av, Ar, Ac, Bv, Br, Bc, nl, gvec, gp, gust_any, dv, dwin, k2, g2, L, sh
                    )
                    for i in range(n):
                        for ll in range(L):
                            xt[i, ll] = x[i, ll] + hh * k2[i, ll]
                    for ll in range(L):
                        dgt[ll] = dg[ll] + hh * g2[ll]
                    _plant_derivative(
                        xt, dgt, u, ts + hh, Av, Ar, Ac, Bv, Br, Bc, nl, gvec, gp, gust_any, dv, dwin, k3, g3, L, sh
                    )
                    for i in range(n):
                        for ll in range(L):
                            xt[i, ll] = x[i, ll] + h * k3[i, ll]
                    for ll in range(L):
                        dgt[ll] = dg[ll] + h * g3[ll]
                    _plant_derivative(
                        xt, dgt, u, ts + h, Av, Ar, Ac, Bv, Br, Bc, nl, gvec, gp, gust_any, dv, dwin, k4, g4, L, sh
                    )
                    for i in range(n):
                        for ll in range(L):
                            x[i, ll] += h / 6.0 * (k1[i, ll] + 2.0 * k2[i, ll] + 2.0 * k3[i, ll] + k4[i, ll])
                    for ll in range(L):
                        dg[ll] += h / 6.0 * (g1[ll] + 2.0 * g2[ll] + 2.0 * g3[ll] + g4[ll])
            for ll in range(L):
                bad[ll] = 0.0
            for i in range(n):
                for ll in range(L):
                    bad[ll] += 0.0 if abs(x[i, ll]) <= bound else 1.0
            n_active -= _retire_failed(active, bad, x, bound, out, g0, acc, k + 1, 1)
            if n_active < L:
                for ll in range(L):
                    if not active[ll]:
                        # a finished lane is still integrated with the others (SIMD): park it at rest
                        for i in range(n):
                            x[i, ll] = 0.0
                        for i in range(m):
                            u[i, ll] = 0.0
            if n_active == 0:
                break
        for ll in range(nl_):
            if active[ll]:
                _finish_lane(out, g0 + ll, acc, ll, n_steps + 1, 0, -1)


@lane
def _retire_failed(active, bad, vals, bound, out, g0, acc, count, status):
    """Finish the active lanes whose ``bad`` is non-zero, naming the first entry of ``vals`` beyond ``bound``.

    Returns how many lanes it finished.

    The failures are counted across lanes first, a loop that vectorises, and searched lane by lane
    only when there is one (a branch per lane every sample cost 5.8 % of a robust Osprey batch).
    """
    n_bad = 0.0
    for ll in range(active.shape[0]):
        n_bad += bad[ll] if active[ll] else 0.0
    retired = 0
    if n_bad != 0.0:
        for ll in range(active.shape[0]):
            if active[ll] and bad[ll] != 0.0:
                for i in range(vals.shape[0]):
                    if not (abs(vals[i, ll]) <= bound):
                        _finish_lane(out, g0 + ll, acc, ll, count, status, i)
                        break
                active[ll] = False
                retired += 1
    return retired


@exact_helper
def _finish_lane(out, r, acc, ll, count, status, index):
    """Write lane ``ll``'s sums and its (samples, status, index) to row ``r`` of ``out``."""
    W = acc.shape[0]
    for k in range(W):
        out[r, k] = acc[k, ll]
    out[r, W] = count
    out[r, W + 1] = status
    out[r, W + 2] = index


@loop
def reference_signals(xm_rec, Am, Bm, um_table, per, second, inv_dt):
    """[x_m, x_m', x_m''] at every sample, by the single-run engine's expressions (see run_loop)."""
    N = xm_rec.shape[0]
    n = xm_rec.shape[1]
    q = Bm.shape[1]
    sig = np.zeros((N, 3 * n))
    um_dot = np.zeros(q)
    for k in range(N):
        r0 = k * per
        rp = (k - 1) * per if k > 0 else 0
        s = sig[k]
        for i in range(n):
            s[i] = xm_rec[k, i]
        for i in range(n):
            s[n + i] = _row(Am, i, s) + _row_of(Bm, i, um_table, r0)
        if second:
            for j in range(q):
                um_dot[j] = (um_table[r0, j] - um_table[rp, j]) * inv_dt
            for i in range(n):
                s[2 * n + i] = _row_at(Am, i, s, n) + _row(Bm, i, um_dot)
    return sig


def reference_trajectory(reference, controller, options, n: int, m: int, C: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x_m, y_m) at every sample, run by :func:`run_loop` itself on a plant that stays at rest.

    The reference model (3.1) does not depend on the plant, so these are exactly the values of
    every single run with the same reference, controller kind and options.
    """
    from risefly.controllers.dispatch import kind_tag

    um_table = reference.sample_inputs(options.input_times())
    N = options.n_steps + 1
    R = np.empty((N, RECORD_ROW.size({"n": n, "m": m})))
    zero_nl = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    signals = np.empty(0) if controller.reads & {"x_m", "x"} else None
    plant = LoopPlant(np.zeros((n, n)), np.zeros((n, m)), C, zero_nl, (np.zeros(n), np.zeros(7)), (np.zeros(m), 0))
    ctrl = LoopLaw(kind_tag(controller.kind), controller.params(), controller.initial_state(),
                   controller.reads_second_derivative)  # fmt: skip
    limits = (False, np.full(m, np.inf), np.full(m, np.inf))
    opts = LoopOptions(options.integrator == "rk4", options.dt, int(options.substeps), np.inf, limits,
                       LoopSpan(0, N - 1, N - 1, 0, 1))  # fmt: skip
    carry = np.concatenate((np.zeros(n), reference.x_m0, np.zeros(m), [0.0]))
    ref = LoopReference(reference.A_m, reference.B_m, um_table)
    count, status, _ = run_loop(plant, None, ref, ctrl, signals, opts, R, None, carry)
    if count != N:  # a controller output went NaN on the resting plant: the reference itself is fine
        raise RuntimeError("reference trajectory: the run at rest stopped early")
    cols = RECORD_ROW.slices({"n": n, "m": m})
    xm = np.ascontiguousarray(R[:, cols["x_m"]])
    ym = np.ascontiguousarray(R[:, cols["y_m"]])
    return xm, ym, um_table
