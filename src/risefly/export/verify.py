"""Replay a compiled-engine run through the numba kernel and through the exported C, sample by sample.

Both controllers get identical inputs (the run's y, y_m and reference signals), so what differs is
only the arithmetic: the numba kernels are compiled with LLVM fast-math (reassociation, FMA
contraction), the C with plain ISO C99 semantics. The difference is reported per channel relative
to that channel's largest |u| over the run (a command that crosses zero has no meaningful
element-wise relative error).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from risefly.controllers.base import Controller
from risefly.controllers.dispatch import kind_tag, step_once
from risefly.engine.compiled import SimOptions
from risefly.record import SimulationRecord
from risefly.reference import ReferenceModel

__all__ = ["Replay", "kernel_commands", "reference_signals", "relative_difference"]


@dataclass(frozen=True)
class Replay:
    """Inputs of one run as a controller sees them: rows of y, y_m and [x_m, x_m', x_m'']."""

    y: np.ndarray
    y_m: np.ndarray
    ref: np.ndarray
    dt: float


def reference_signals(reference: ReferenceModel, options: SimOptions, x_m: np.ndarray) -> np.ndarray:
    """[x_m, x_m', x_m''] per sample, as :func:`risefly.engine.kernel.run_loop` forms them.

    x_m' = A_m x_m + B_m u_m(t_k), x_m'' = A_m x_m' + B_m u_m', u_m' by backward difference of
    the samples (0 at t = 0).
    """
    per = options.substeps if options.integrator == "euler" else 2 * options.substeps
    um = reference.sample_inputs(options.input_times())
    k = np.arange(x_m.shape[0])
    um_k = um[k * per]
    um_prev = um[np.maximum(k - 1, 0) * per]
    xmd = x_m @ reference.A_m.T + um_k @ reference.B_m.T
    xmdd = xmd @ reference.A_m.T + ((um_k - um_prev) / options.dt) @ reference.B_m.T
    return np.hstack([x_m, xmd, xmdd])


def replay_of(record: SimulationRecord, reference: ReferenceModel, options: SimOptions) -> Replay:
    """The controller inputs of a finished run."""
    return Replay(record.y, record.y_m, reference_signals(reference, options, record.x_m), options.dt)


def kernel_commands(controller: Controller, replay: Replay) -> tuple[np.ndarray, np.ndarray]:
    """U per sample from the numba kernel on ``replay``'s inputs, and its final state vector."""
    tag, params, state = kind_tag(controller.kind), controller.params(), controller.initial_state()
    U = np.zeros_like(replay.y)
    u = np.zeros(controller.m)
    xv = np.zeros(replay.ref.shape[1] // 3)
    reads = bool(controller.reads & {"x_m", "x"})
    none = np.empty(0)
    for k in range(replay.y.shape[0]):
        y, ym = replay.y[k], replay.y_m[k]
        step_once(tag, params, state, k * replay.dt, replay.dt, y - ym, y, ym, replay.ref[k] if reads else none, xv, u)
        U[k] = u
    return U, state


def relative_difference(u: np.ndarray, reference: np.ndarray) -> float:
    """Max over channels of max_k |u - reference| / max_k |reference| (per channel)."""
    scale = np.abs(reference).max(axis=0)
    scale[scale == 0] = 1.0
    return float((np.abs(u - reference).max(axis=0) / scale).max())
