"""Tracking metrics of a run, eqs. (7.2)-(7.5) and the quadratic index (4.7)-(4.8).

Per output (named): steady-state error (the thesis' "maximum steady state error": the mean of
|e| over the last 5 s, Sec. 3.4.1/7.1), RMS error (7.2), error standard deviation (7.4,
population form 1/n), mean squared error and RMS of the reference y_m. Per input: RMS (7.3) and
standard deviation (7.5). The quadratic index J = int 1/2 (e^T Q e + u^T R u) dt of (4.7)-(4.8)
is summed over the samples with weight dt (rectangle rule, the samples being ZOH values).

A record's metrics come from one compiled pass over its rows (:func:`_record_sums`): the
engine's record columns are strided views of one row-major buffer, over which NumPy's
reductions and copies run four elements per inner loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from risefly.errors import InputError
from risefly.jit import kernel, loop
from risefly.record import SimulationRecord
from risefly.validation import spd_matrix

#: Length of the trailing window of the steady-state error [s] (thesis: "the last 5 seconds").
SS_WINDOW_S = 5.0


@dataclass
class Metrics:
    """Metrics of one run; maps are keyed by output or input name."""

    rms_error: dict[str, float]
    ss_error: dict[str, float]
    std_error: dict[str, float]
    mse: dict[str, float]
    rms_reference: dict[str, float]
    rms_input: dict[str, float]
    std_input: dict[str, float]
    J: float
    mse_mean: float
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (the ``metrics`` object of ``--json``)."""
        out: dict[str, Any] = {
            "rms_error": self.rms_error,
            "ss_error": self.ss_error,
            "std_error": self.std_error,
            "mse": self.mse,
            "rms_reference": self.rms_reference,
            "rms_input": self.rms_input,
            "std_input": self.std_input,
            "J": self.J,
            "mse_mean": self.mse_mean,
        }
        out.update(self.extra)
        return out


#: Weight matrices already checked, by their bytes: a scenario passes the same Q and R every run, and
#: the eigenvalue check costs about as much as the rest of a short record's metrics. At most 64
#: kept; callers get copies, so a kept matrix is never written.
_CHECKED: dict[tuple[int, bytes], np.ndarray] = {}


def _weights(W: object, m: int, name: str) -> np.ndarray:
    if W is None:
        return np.eye(m)
    if not (isinstance(W, np.ndarray) and W.dtype == np.float64 and W.shape == (m, m)):
        return spd_matrix(W, m, name)
    key = (m, W.tobytes())
    M = _CHECKED.get(key)
    if M is None:
        M = spd_matrix(W, m, name)  # raises for a bad matrix: only good ones are kept
        if len(_CHECKED) < 64:
            _CHECKED[key] = M
    return M.copy()  # writable, as np.eye is: one compiled signature of the pass, not two


def compute_metrics(
    rec: SimulationRecord, Q: object = None, R: object = None, ss_window: float = SS_WINDOW_S
) -> Metrics:
    """Compute :class:`Metrics` of a record.

    Parameters
    ----------
    rec : SimulationRecord
    Q, R : array_like, optional
        Weights of J (a scalar or diagonal is ``value * I``); identity by default.
    ss_window : float
        Trailing window of the steady-state error [s].

    Returns
    -------
    Metrics
    """
    if rec.stream is not None:
        return _from_stream(rec, Q, R, ss_window)
    y, y_m, u = (np.asarray(a, dtype=float) for a in (rec.y, rec.y_m, rec.u))
    N, p = y.shape
    q = u.shape[1]
    if N == 0:
        raise InputError("the record is empty: nothing to measure")
    Qm = _weights(Q, p, "Q")
    Rm = _weights(R, q, "R")
    t = np.asarray(rec.t, dtype=float)
    out = np.empty(3 * (p + q) + 2 * p + 2)
    _record_sums(y, y_m, u, t, t[-1] - ss_window + 0.5 * rec.dt, Qm, Rm, out)
    c = p + q
    sq, m2 = out[:c] / N, out[2 * c : 3 * c] / N

    def per(names: tuple[str, ...], values: np.ndarray) -> dict[str, float]:
        return dict(zip(names, values.tolist(), strict=True))

    return Metrics(
        rms_error=per(rec.outputs, np.sqrt(sq[:p])),
        ss_error=per(rec.outputs, out[3 * c + p : 3 * c + 2 * p] / out[-1]),
        std_error=per(rec.outputs, np.sqrt(m2[:p])),
        mse=per(rec.outputs, sq[:p]),
        rms_reference=per(rec.outputs, np.sqrt(out[3 * c : 3 * c + p] / N)),
        rms_input=per(rec.inputs, np.sqrt(sq[p:])),
        std_input=per(rec.inputs, np.sqrt(m2[p:])),
        J=0.5 * rec.dt * float(out[-2]),
        mse_mean=float(sq[:p].sum() / p),  # np.mean's own sum and division, without its 5 us of dispatch
    )


#: Samples per block of :func:`fold_signal` (the engine's streamed metrics and :func:`_record_sums`;
#: the engine's ring of the steady-state window is a whole number of blocks).
BLOCK = 256


@kernel
def fold_signal(acc, mean_at, m2_at, sq_at, block, row, nb, count):
    """Fold ``block[row, :nb]`` into ``acc[mean_at]``, ``acc[m2_at]`` (squared deviations), ``acc[sq_at]``.

    ``count``: the samples folded in once this block is, the block's ``nb`` included.

    Chan, Golub and LeVeque's pairwise update: the block's own mean and squared deviations (two
    passes), then mean += d nb / n, M2 += M2_b + d^2 n_a nb / n with d the difference of the means;
    no E[c^2] - E[c]^2 cancellation, and the block sums vectorise.
    """
    s = 0.0
    for r in range(nb):
        s += block[row, r]
    mb = s / nb
    d2 = 0.0
    sq = 0.0
    for r in range(nb):
        c = block[row, r]
        d2 += (c - mb) * (c - mb)
        sq += c * c
    na = count - nb
    d = mb - acc[mean_at]
    acc[mean_at] += d * (nb / count)
    acc[m2_at] += d2 + d * d * (na * (nb / count))
    acc[sq_at] += sq


@loop
def _record_sums(y, y_m, u, t, t_from, Q, R, out):
    """The sums of :func:`compute_metrics` over a record of N samples, p outputs and q inputs.

    ``out`` receives, per channel c of e = y - y_m (3.2), then of u: sum c^2 [p + q] for
    (7.2)-(7.3), mean c [p + q], sum (c - mean c)^2 [p + q] for (7.4)-(7.5); then sum y_m^2 [p],
    sum |e| over the steady-state window [p] (the samples with t >= ``t_from``, or the last one when
    there is none), sum_k e_k^T Q e_k + u_k^T R u_k of (4.7)-(4.8) [1] and the window's samples
    [1]. The engine's algorithm (:func:`fold_signal`): the record's rows are copied by blocks of
    :data:`BLOCK` samples into signal-major rows, whose sums vectorise; means and squared
    deviations are combined block by block (Chan, Golub and LeVeque), so no E[c^2] - E[c]^2
    cancellation. The diagonal of Q and R weighs the sums of squares; the off-diagonal products
    are summed only when some off-diagonal weight is non-zero.
    """
    N, p = y.shape
    q = u.shape[1]
    c = p + q
    cross = False
    for i in range(p):
        for j in range(p):
            cross = cross or (i != j and Q[i, j] != 0.0)
    for i in range(q):
        for j in range(q):
            cross = cross or (i != j and R[i, j] != 0.0)
    # rows: e (p), u (q), y_m (p), the window's mask; local accumulators in ``out``'s order
    blk = np.empty((c + p + 1, BLOCK))
    acc = np.zeros(3 * c)
    ym_sq = np.zeros(p)
    tail_abs = np.zeros(p)
    J = 0.0
    n_tail = 0.0
    for k0 in range(0, N, BLOCK):
        nb = min(BLOCK, N - k0)
        # four samples a time (constant trip counts: a signal row gets runs of four stores, one SIMD
        # store): the copy is 30 % faster than one sample a time (performance page); then the rest
        n4 = nb - nb % 4
        for r0 in range(0, n4, 4):
            for i in range(p):
                for j in range(4):
                    blk[i, r0 + j] = y[k0 + r0 + j, i] - y_m[k0 + r0 + j, i]
                    blk[c + i, r0 + j] = y_m[k0 + r0 + j, i]
            for i in range(q):
                for j in range(4):
                    blk[p + i, r0 + j] = u[k0 + r0 + j, i]
            for j in range(4):
                blk[c + p, r0 + j] = 1.0 if t[k0 + r0 + j] >= t_from else 0.0
        for r in range(n4, nb):
            k = k0 + r
            for i in range(p):
                blk[i, r] = y[k, i] - y_m[k, i]
                blk[c + i, r] = y_m[k, i]
            for i in range(q):
                blk[p + i, r] = u[k, i]
            blk[c + p, r] = 1.0 if t[k] >= t_from else 0.0
        for ch in range(c):
            fold_signal(acc, c + ch, 2 * c + ch, ch, blk, ch, nb, k0 + nb)
        for i in range(p):
            s2 = 0.0
            sa = 0.0
            for r in range(nb):
                s2 += blk[c + i, r] * blk[c + i, r]
                sa += blk[c + p, r] * abs(blk[i, r])
            ym_sq[i] += s2
            tail_abs[i] += sa
        for r in range(nb):
            n_tail += blk[c + p, r]
        if cross:
            for i in range(c):
                for j in range(i):
                    w = 0.0
                    if i < p:
                        w = Q[i, j] + Q[j, i]
                    elif j >= p:
                        w = R[i - p, j - p] + R[j - p, i - p]
                    if w != 0.0:
                        s2 = 0.0
                        for r in range(nb):
                            s2 += blk[i, r] * blk[j, r]
                        J += w * s2
    if n_tail == 0.0:  # a window shorter than a sample: the last sample
        n_tail = 1.0
        for i in range(p):
            tail_abs[i] = abs(y[N - 1, i] - y_m[N - 1, i])
    for i in range(p):
        J += Q[i, i] * acc[i]
        out[3 * c + i] = ym_sq[i]
        out[3 * c + p + i] = tail_abs[i]
    for i in range(q):
        J += R[i, i] * acc[p + i]
    for i in range(3 * c):
        out[i] = acc[i]
    out[3 * c + 2 * p] = J
    out[3 * c + 2 * p + 1] = n_tail


def _from_stream(rec: SimulationRecord, Q: object, R: object, ss_window: float) -> Metrics:
    """The same metrics from the accumulators streamed in the loop (every sample, any record).

    Sums by blocks of samples (NumPy sums pairwise, so the two agree to rounding, about 1e-13
    relative); means and squared deviations by blocks combined pairwise (Chan, Golub and LeVeque);
    J = dt/2 (tr(Q See) + tr(R Suu)) with See, Suu the sums of e e^T, u u^T, so any weights apply
    afterwards; the steady-state window from the ring of the last samples' e, selected exactly as
    a record's in :func:`_record_sums` (t >= t_last - window + dt/2, else the last sample).
    """
    st = rec.stream
    N, dt = st["count"], st["dt"]
    m = len(rec.outputs)
    Qm = _weights(Q, m, "Q")
    Rm = _weights(R, len(rec.inputs), "R")
    t_last = (N - 1) * dt
    ring_t, ring_e = st["ring_t"], st["ring_e"]
    tail = ring_t >= t_last - ss_window + 0.5 * dt
    if not tail.any():
        tail = ring_t == t_last

    def per(names: tuple[str, ...], values: np.ndarray) -> dict[str, float]:
        return {name: float(v) for name, v in zip(names, values, strict=True)}

    See, Suu = st["See"].reshape(m, m), st["Suu"].reshape(m, m)
    J = 0.5 * dt * float(np.sum(Qm * See) + np.sum(Rm * Suu))
    return Metrics(
        rms_error=per(rec.outputs, np.sqrt(st["e_sq"] / N)),
        ss_error=per(rec.outputs, np.mean(np.abs(ring_e[:, tail]), axis=1)),
        std_error=per(rec.outputs, np.sqrt(st["e_m2"] / N)),
        mse=per(rec.outputs, st["e_sq"] / N),
        rms_reference=per(rec.outputs, np.sqrt(st["ym_sq"] / N)),
        rms_input=per(rec.inputs, np.sqrt(st["u_sq"] / N)),
        std_input=per(rec.inputs, np.sqrt(st["u_m2"] / N)),
        J=J,
        mse_mean=float(np.mean(st["e_sq"] / N)),
    )


def average_metrics(items: list[Metrics]) -> Metrics:
    """Average several runs' metrics entry by entry (the thesis' "average ... over 5 runs")."""
    if not items:
        raise InputError("no runs to average")

    def avg(attr: str) -> dict[str, float]:
        maps = [getattr(mt, attr) for mt in items]
        return {k: float(np.mean([mp[k] for mp in maps])) for k in maps[0]}

    return Metrics(
        rms_error=avg("rms_error"),
        ss_error=avg("ss_error"),
        std_error=avg("std_error"),
        mse=avg("mse"),
        rms_reference=avg("rms_reference"),
        rms_input=avg("rms_input"),
        std_input=avg("std_input"),
        J=float(np.mean([mt.J for mt in items])),
        mse_mean=float(np.mean([mt.mse_mean for mt in items])),
    )
