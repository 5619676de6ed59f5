"""Tracking metrics of a run, eqs. (7.2)-(7.5) and the quadratic index (4.7)-(4.8).

Per output (named): steady-state error (the thesis' "maximum steady state error": the mean of
|e| over the last 5 s, Sec. 3.4.1/7.1), RMS error (7.2), error standard deviation (7.4,
population form 1/n), mean squared error and RMS of the reference y_m. Per input: RMS (7.3) and
standard deviation (7.5). The quadratic index J = int 1/2 (e^T Q e + u^T R u) dt of (4.7)-(4.8)
is summed over the samples with weight dt (rectangle rule, the samples being ZOH values).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from risefly.errors import InputError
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


def _weights(W: object, m: int, name: str) -> np.ndarray:
    return np.eye(m) if W is None else spd_matrix(W, m, name)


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
    e, u = rec.e, rec.u
    if e.shape[0] == 0:
        raise InputError("the record is empty: nothing to measure")
    Qm = _weights(Q, e.shape[1], "Q")
    Rm = _weights(R, u.shape[1], "R")
    tail = rec.t >= rec.t[-1] - ss_window + 0.5 * rec.dt
    if not tail.any():
        tail[-1] = True

    def per(names: tuple[str, ...], values: np.ndarray) -> dict[str, float]:
        return {name: float(v) for name, v in zip(names, values, strict=True)}

    J = 0.5 * rec.dt * float(np.einsum("ki,ij,kj->", e, Qm, e) + np.einsum("ki,ij,kj->", u, Rm, u))
    return Metrics(
        rms_error=per(rec.outputs, np.sqrt(np.mean(e**2, axis=0))),
        ss_error=per(rec.outputs, np.mean(np.abs(e[tail]), axis=0)),
        std_error=per(rec.outputs, np.std(e, axis=0)),
        mse=per(rec.outputs, np.mean(e**2, axis=0)),
        rms_reference=per(rec.outputs, np.sqrt(np.mean(rec.y_m**2, axis=0))),
        rms_input=per(rec.inputs, np.sqrt(np.mean(u**2, axis=0))),
        std_input=per(rec.inputs, np.std(u, axis=0)),
        J=J,
        mse_mean=float(np.mean(e**2)),
    )


def _from_stream(rec: SimulationRecord, Q: object, R: object, ss_window: float) -> Metrics:
    """The same metrics from the accumulators streamed in the loop (every sample, any record).

    Sums in sample order (NumPy sums pairwise, so the two agree to rounding, about 1e-13
    relative); standard deviations by Welford's update; J = dt/2 (tr(Q See) + tr(R Suu)) with
    See, Suu the sums of e e^T, u u^T, so any weights apply afterwards; the steady-state window
    from the ring of the last samples' |e|, selected exactly as the record's ``tail`` below.
    """
    st = rec.stream
    N, dt = st["count"], st["dt"]
    m = len(rec.outputs)
    Qm = _weights(Q, m, "Q")
    Rm = _weights(R, len(rec.inputs), "R")
    t_last = (N - 1) * dt
    ring_t, ring_e = st["ring_t"], st["ring_abs_e"]
    tail = ring_t >= t_last - ss_window + 0.5 * dt
    if not tail.any():
        tail = ring_t == t_last

    def per(names: tuple[str, ...], values: np.ndarray) -> dict[str, float]:
        return {name: float(v) for name, v in zip(names, values, strict=True)}

    See, Suu = st["See"].reshape(m, m), st["Suu"].reshape(m, m)
    J = 0.5 * dt * float(np.sum(Qm * See) + np.sum(Rm * Suu))
    return Metrics(
        rms_error=per(rec.outputs, np.sqrt(st["e_sq"] / N)),
        ss_error=per(rec.outputs, np.mean(ring_e[tail], axis=0)),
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
