"""Robustness to model error: every controller flies many randomly perturbed plants.

The thesis' claim is that the robust family needs only the sign matrix D of CB. This study tests
it: A and B are perturbed entry by entry, A_ij (1 + s a_ij), B_ij (1 + s b_ij) with a, b uniform in
[-1, 1] (zeros stay zero: the structure of the model is kept, its numbers are not), and every
controller, designed on the NOMINAL model, is run on each draw. The score of a run is its
worst-axis relative RMS error, max_j rms(e_j) / rms(y_m,j); a run that diverges scores inf and is
counted. A run *fails* when it diverges or its score exceeds the study's threshold; the failure
count k of n comes with its Clopper-Pearson interval (:func:`risefly.montecarlo.stats.failure_intervals`).

The perturbation is written as the Monte Carlo ``[uncertainty]`` table of
:func:`uncertainty_tables` (targets ``A`` and ``B``, uniform on [-s, s], mode ``relative``), so
the study runs in the batched engine (:class:`risefly.montecarlo.sweep.Sweep`, chunk by chunk on
every core) and :func:`perturbed_plants` returns, as single-run plants, exactly the plants the
batched study flew (same seed, same chunks, same draws).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from risefly.models.plant import Plant
from risefly.montecarlo.stats import failure_intervals
from risefly.montecarlo.sweep import Sweep, SweepSpec, chunk_normals
from risefly.montecarlo.uncertainty import parse_uncertainty, perturbed_matrices

#: Runs per chunk: the progress tick (and with it the Ctrl-C check) comes once per chunk; 16 groups of
#: 64 lanes, so two threads share a chunk evenly.
CHUNK = 1024


@dataclass
class RobustnessResult:
    """Scores of one controller over the draws (inf where the run diverged), failures and their bounds."""

    controller: str
    scores: np.ndarray
    diverged: int
    simulate_s: float
    failures: int = 0
    failure: dict[str, Any] = field(default_factory=dict)
    setup_s: float = 0.0  # building the sweep (the reference trajectory); a cold kernel compiles in chunk 0


def uncertainty_tables(spread: float, draws: int, seed: int, threshold: float = math.inf) -> dict[str, Any]:
    """The study's perturbation and failure criterion as scenario ``[uncertainty]``/``[requirement]`` tables.

    Parameters
    ----------
    spread : float
        Relative half-width of the perturbation (0.3 for +-30 %).
    draws, seed : int
    threshold : float
        A run fails when its worst-axis relative RMS error exceeds it (or it diverges).
    """
    entry = {"distribution": "uniform", "lo": -float(spread), "hi": float(spread), "mode": "relative"}
    requirement: dict[str, Any] = {"no_divergence": True}
    if math.isfinite(threshold):
        requirement["worst_relative_rms_error"] = float(threshold)
    return {
        "uncertainty": {
            "draws": int(draws),
            "seed": int(seed),
            "parameter": [{"target": "A", **entry}, {"target": "B", **entry}],
        },
        "requirement": requirement,
    }


def robustness_sweep(
    scenario: str,
    controller: str,
    spread: float,
    draws: int,
    seed: int,
    overrides: Mapping[str, Any] | None = None,
    threshold: float = math.inf,
) -> Sweep:
    """The batched sweep of one controller of the study (scenario overrides plus :func:`uncertainty_tables`)."""
    ov = {**dict(overrides or {}), **uncertainty_tables(spread, draws, seed, threshold)}
    return Sweep(SweepSpec(scenario, controller, ov, chunk_size=CHUNK))


def perturbed_plants(plant: Plant, spread: float, draws: int, seed: int) -> list[Plant]:
    """``draws`` copies of ``plant`` with A and B scaled entry-wise by U[1 - spread, 1 + spread].

    These are the plants the batched study flies for the same ``seed`` (chunks of :data:`CHUNK`
    runs, draws of :func:`uncertainty_tables`), for the single-run engine.

    Parameters
    ----------
    plant : Plant
    spread : float
        Relative half-width of the perturbation (0.3 for +-30 %).
    draws : int
    seed : int
        The same seed gives the same plants.

    Returns
    -------
    list of Plant
    """
    model = parse_uncertainty(uncertainty_tables(spread, draws, seed), SimpleNamespace(plant=plant))
    out = []
    for c in range(math.ceil(draws / CHUNK)):
        rows = min(CHUNK, draws - c * CHUNK)
        values = model.values(chunk_normals(seed, c, rows, len(model.variables)))
        A, B = perturbed_matrices(plant, model.variables, values)
        out.extend(plant.with_matrices(A[r], B[r]) for r in range(rows))
    return out


def relative_rms_score(y: np.ndarray, y_m: np.ndarray) -> float:
    """max_j rms(y_j - y_m,j) / rms(y_m,j) (axes whose reference is identically 0 use 1 instead)."""
    err = np.sqrt(np.mean((y - y_m) ** 2, axis=0))
    ref = np.sqrt(np.mean(y_m**2, axis=0))
    return float(np.max(err / np.where(ref > 0.0, ref, 1.0)))


def robustness_runs(
    scenario: str,
    controllers: Sequence[str],
    spread: float,
    draws: int,
    seed: int,
    tick: Callable[[int], None] | None = None,
    overrides: Mapping[str, Any] | None = None,
    threshold: float = math.inf,
    threads: int | None = None,
) -> dict[str, RobustnessResult]:
    """Run every controller of ``controllers`` on the same ``draws`` perturbed plants (batched engine).

    Parameters
    ----------
    scenario : str
        Shipped scenario name or TOML path (reference, x0, horizon, gains).
    controllers : sequence of str
        Controller names; each is built on the nominal plant of the scenario.
    spread, draws, seed
        See :func:`perturbed_plants`.
    tick : callable, optional
        Called with the number of runs of each chunk once it is done (progress; Ctrl-C is checked there).
    overrides : mapping, optional
        Scenario overrides applied before the controller is switched (e.g. ``{"x0": 0.0}``).
    threshold : float
        Failure threshold on the worst-axis relative RMS error (a diverged run always fails).
    threads : int, optional
        Threads sharing each chunk (default: every core).

    Returns
    -------
    dict
        Controller name -> :class:`RobustnessResult`.
    """
    tick = tick or (lambda k: None)
    threads = threads or os.cpu_count() or 1
    results = {}
    for name in controllers:
        t0 = time.perf_counter()
        sweep = robustness_sweep(scenario, name, spread, draws, seed, overrides, threshold)
        setup = time.perf_counter() - t0  # no warm-up batch: in --quick mode it would double the work
        scores = np.empty(draws)
        failures = 0
        elapsed = 0.0
        for c in range(sweep.n_chunks):
            first, rows = sweep.chunk_rows(c)
            t1 = time.perf_counter()
            cols = sweep.chunk_table(c, threads)
            elapsed += time.perf_counter() - t1
            scores[first : first + rows] = cols["worst_relative_rms_error"]
            failures += int(np.sum(~cols["passed"]))
            tick(rows)
        results[name] = RobustnessResult(
            name,
            scores,
            int(np.sum(~np.isfinite(scores))),
            elapsed,
            failures,
            failure_intervals(failures, draws),
            setup,
        )
    return results
