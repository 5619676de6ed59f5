"""The set-up of Table 7.2 (Sec. 7.1), which the studies run and the analyses of :mod:`risefly.thesis` compare.

The Osprey case of Sec. 3.4.1 run five times from x^i(0) = (i - 1) 1_8, i = 1..5 (7.1),
x_m(0) = 0, 10 s, 1 ms, gains (3.30)-(3.31), no actuator limits; each metric is averaged over the
five runs. Its rows are named by output; the input rows by the output each input mainly drives.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from risefly.engine import simulate
from risefly.metrics import Metrics
from risefly.record import SimulationRecord
from risefly.scenario import load_scenario

#: Table 7.2 row label -> (output name, input name).
TABLE_7_2_ROWS: dict[str, tuple[str, str]] = {
    "velocity": ("velocity", "thrust"),
    "pitch": ("pitch_rate", "elevator"),
    "roll": ("roll_rate", "aileron"),
    "yaw": ("yaw_rate", "rudder"),
}

#: Table 7.2 metric keys of ``published.toml`` -> (row label, Metrics attribute, the row reads an input).
TABLE_7_2_METRICS: dict[str, tuple[str, str, bool]] = {
    "ss": ("avg. max SS error", "ss_error", False),
    "rms": ("avg. RMS error", "rms_error", False),
    "urms": ("avg. RMS input", "rms_input", True),
    "estd": ("error std", "std_error", False),
    "ustd": ("input std", "std_input", True),
}


def table_7_2_initial_states(n: int = 8) -> list[np.ndarray]:
    """The five initial states of (7.1): x^i(0) = (i - 1) * ones(n)."""
    return [np.full(n, float(i - 1)) for i in range(1, 6)]


def table_7_2_runs(controller: str = "robust", overrides: dict[str, Any] | None = None) -> list[SimulationRecord]:
    """Run the five simulations of Table 7.2 for one controller (shipped ``osprey`` scenario)."""
    ov = {"controller": {"name": controller}}
    ov.update(overrides or {})
    sc = load_scenario("osprey", ov)
    return [simulate(sc.plant, sc.controller, sc.reference, x0, sc.options) for x0 in table_7_2_initial_states()]


def table_7_2_entries(avg: Metrics) -> Iterator[tuple[str, str, str, str, float]]:
    """(metric key, metric label, row, signal, value) of every Table 7.2 cell, in the thesis' order.

    Parameters
    ----------
    avg : Metrics
        One controller's metrics averaged over the five runs.
    """
    for key, (label, attr, is_input) in TABLE_7_2_METRICS.items():
        for row, (output, inp) in TABLE_7_2_ROWS.items():
            signal = inp if is_input else output
            yield key, label, row, signal, getattr(avg, attr)[signal]


def table_7_2_batched(controller: str = "robust", overrides: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """The five runs of Table 7.2 in the batched engine (:class:`risefly.montecarlo.sweep.Sweep`).

    The five initial states of (7.1) are written as the values of an ``x0`` uncertainty in
    ``replace`` mode, so the batch flies exactly :func:`table_7_2_runs`' set-up; returns, per run,
    its metric columns (``rms_error.velocity``, ``std_input.rudder``, ..., ``samples``).
    """
    from risefly.montecarlo.sweep import Sweep, SweepSpec  # the studies need the batched engine only here

    ov: dict[str, Any] = {"controller": {"name": controller}}
    ov.update(overrides or {})
    x0 = {"target": "x0", "distribution": "uniform", "lo": 0.0, "hi": 4.0, "mode": "replace"}
    ov["uncertainty"] = {"draws": 5, "parameter": [x0]}
    sweep = Sweep(SweepSpec("osprey", controller, ov))
    cols = sweep.evaluate(np.array(table_7_2_initial_states(sweep.n)))
    return [{k: v[r] for k, v in cols.items()} for r in range(5)]
