"""Robustness to model error: every controller flies many randomly perturbed plants.

The thesis' claim is that the robust family needs only the sign matrix D of CB. This study tests
it: A and B are perturbed entry by entry, A_ij (1 + s a_ij), B_ij (1 + s b_ij) with a, b uniform in
[-1, 1] (zeros stay zero: the structure of the model is kept, its numbers are not), and every
controller, designed on the NOMINAL model, is run on each draw. The score of a run is its
worst-axis relative RMS error, max_j rms(e_j) / rms(y_m,j); a run that diverges scores inf and is
counted.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from risefly.engine import simulate
from risefly.models.plant import Plant
from risefly.scenario import deep_update, load_scenario


@dataclass
class RobustnessResult:
    """Scores of one controller over the draws (inf where the run diverged)."""

    controller: str
    scores: np.ndarray
    diverged: int
    simulate_s: float


def perturbed_plants(plant: Plant, spread: float, draws: int, seed: int) -> list[Plant]:
    """``draws`` copies of ``plant`` with A and B scaled entry-wise by U[1 - spread, 1 + spread].

    Parameters
    ----------
    plant : Plant
    spread : float
        Relative half-width of the perturbation (0.3 for +-30 %).
    draws : int
    seed : int
        Seed of ``numpy.random.default_rng``: the same seed gives the same plants.

    Returns
    -------
    list of Plant
    """
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(draws):
        A = plant.A * (1.0 + spread * rng.uniform(-1.0, 1.0, plant.A.shape))
        B = plant.B * (1.0 + spread * rng.uniform(-1.0, 1.0, plant.B.shape))
        out.append(plant.with_matrices(A, B))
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
) -> dict[str, RobustnessResult]:
    """Run every controller of ``controllers`` on the same ``draws`` perturbed plants.

    Parameters
    ----------
    scenario : str
        Shipped scenario name or TOML path (reference, x0, horizon, gains).
    controllers : sequence of str
        Controller names; each is built on the nominal plant of the scenario.
    spread, draws, seed
        See :func:`perturbed_plants`.
    tick : callable, optional
        Called with 1 after each simulation.
    overrides : mapping, optional
        Scenario overrides applied before the controller is switched (e.g. ``{"x0": 0.0}``).

    Returns
    -------
    dict
        Controller name -> :class:`RobustnessResult`.
    """
    tick = tick or (lambda k: None)
    base = dict(overrides or {})
    nominal = load_scenario(scenario, base)
    plants = perturbed_plants(nominal.plant, spread, draws, seed)
    results = {}
    for name in controllers:
        sc = load_scenario(scenario, deep_update(dict(base), {"controller": {"name": name}}))
        scores = np.empty(draws)
        elapsed = 0.0
        for i, plant in enumerate(plants):
            rec = simulate(plant, sc.controller, sc.reference, sc.x0, sc.options)
            elapsed += rec.simulate_s
            scores[i] = relative_rms_score(rec.y, rec.y_m) if rec.ok else np.inf
            tick(1)
        results[name] = RobustnessResult(name, scores, int(np.sum(~np.isfinite(scores))), elapsed)
    return results
