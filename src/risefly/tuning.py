"""Gain tuning: one self-tuning run from (poor) initial gains, freeze, re-run (thesis Sec. 3.3-3.4).

See :mod:`risefly.controllers.selftuning` for the online law and its motivation. The tuned gains
are written back into a scenario file by :func:`write_scenario`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from risefly.controllers import RobustController, SelfTuningRobustController
from risefly.engine import simulate
from risefly.errors import DivergedError, InputError
from risefly.metrics import Metrics, compute_metrics
from risefly.record import SimulationRecord
from risefly.scenario import Scenario


@dataclass
class TuneResult:
    """Outcome of :func:`tune_gains`."""

    K: np.ndarray
    beta: np.ndarray
    initial: dict[str, list[float]]
    tuning_record: SimulationRecord
    frozen: Metrics
    scenario_gains: Metrics
    final_growth_per_s: dict[str, float]


def tune_gains(
    sc: Scenario,
    K0: object = 1.0,
    beta0: object = 1.0,
    gamma_K: float = 100.0,
    gamma_beta: float = 100.0,
    K_max: object = np.inf,
    beta_max: object = np.inf,
) -> TuneResult:
    """Tune K and beta of the robust controller on scenario ``sc``.

    Parameters
    ----------
    sc : Scenario
        Its controller must belong to the thesis' robust family (for D and Lambda).
    K0, beta0 : float or array_like
        Initial gains of the tuning run.
    gamma_K, gamma_beta : float
        Adaptation rates.
    K_max, beta_max : float or array_like
        Ceilings of the tuned gains (projection; default none).

    Returns
    -------
    TuneResult
        Tuned gains, the tuning run, and metrics of the frozen re-run next to those of the
        scenario's own gains.

    Raises
    ------
    DivergedError
        The tuning run diverged (rates too large for the sampled loop).
    """
    base = sc.controller
    if not isinstance(base, RobustController):
        raise InputError(f"tune works on the thesis' robust family; scenario controller is {base.name}")
    tuner = SelfTuningRobustController(
        D=base.D,
        K=K0,
        beta=beta0,
        Lambda=base.Lambda,
        gamma_K=gamma_K,
        gamma_beta=gamma_beta,
        sign_function=base.sign_function,
        tanh_gain=base.tanh_gain,
        K_max=K_max,
        beta_max=beta_max,
    )
    rec = simulate(sc.plant, tuner, sc.reference, sc.x0, sc.options)
    if not rec.ok:
        raise DivergedError(f"tuning run {rec.failure}; lower --gamma-K/--gamma-beta", rec)
    g = tuner.tuned_gains(rec.meta["controller_state"])
    K, beta = np.array(g["K"]), np.array(g["beta"])
    frozen = RobustController(
        D=base.D, K=K, beta=beta, Lambda=base.Lambda, sign_function=base.sign_function, tanh_gain=base.tanh_gain
    )
    fr = simulate(sc.plant, frozen, sc.reference, sc.x0, sc.options)
    ref = simulate(sc.plant, base, sc.reference, sc.x0, sc.options)
    if not fr.ok:
        raise DivergedError(f"re-run with the tuned gains {fr.failure}", fr)
    # residual growth of K over the last second of the tuning run, in % per second (a shorter run)
    growth = {name: 0.0 for name in rec.outputs}
    if sc.options.horizon > 2.0:
        short = replace(sc.options, horizon=sc.options.horizon - 1.0)
        early = simulate(sc.plant, tuner, sc.reference, sc.x0, short)
        K_early = np.array(tuner.tuned_gains(early.meta["controller_state"])["K"])
        growth = {name: float(100.0 * (K[i] - K_early[i]) / K[i]) for i, name in enumerate(rec.outputs)}
    return TuneResult(
        K,
        beta,
        {"K": tuner.K.tolist(), "beta": tuner.beta.tolist()},
        rec,
        compute_metrics(fr, sc.Q, sc.R),
        compute_metrics(ref, sc.Q, sc.R),
        growth,
    )


def _plain(v: Any, where: str) -> Any:
    """``v`` with numpy arrays and scalars as Python lists and numbers (what ``tomli_w`` writes)."""
    if isinstance(v, Mapping):
        return {str(k): _plain(x, f"{where}.{k}" if where else str(k)) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        return _plain(v.tolist(), where)
    if isinstance(v, list | tuple):
        return [_plain(x, where) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    if v is None:  # TOML has no null
        raise InputError(f"cannot write {where} = None to TOML: give it a value or leave the key out")
    return v


def to_toml(data: Mapping[str, Any]) -> str:
    """Serialise scenario data (tables, arrays, numbers, strings, booleans) as TOML.

    Keys are quoted where TOML needs it (names with spaces or quotes), so the file reads back
    with :mod:`tomllib` to the same data.
    """
    try:
        return tomli_w.dumps(_plain(data, ""))
    except TypeError as exc:  # a value of a type TOML cannot hold
        raise InputError(f"cannot write the scenario to TOML: {exc}") from None


def write_scenario(data: dict[str, Any], path: str | Path) -> Path:
    """Write scenario data to ``path`` (one-line error if the file cannot be written)."""
    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(to_toml(data))
    except OSError as exc:
        raise InputError(f"cannot write {out}: {exc.strerror}") from None
    return out
