"""Uncertainty and requirements as data: the ``[uncertainty]`` and ``[requirement]`` tables.

A scenario's ``[uncertainty]`` table says what varies from run to run::

    [uncertainty]
    draws = 10000
    seed = 1
    [[uncertainty.parameter]]
    target = "A"                      # every non-zero entry of A, each drawn independently
    distribution = "uniform"
    lo = -0.3
    hi = 0.3
    mode = "relative"                 # value (1 + d)

Targets: ``A`` / ``B`` (all entries), ``A[pitch_rate,velocity]`` (one entry, row = state,
column = state or input), ``A[pitch_rate,*]`` (a row), ``A[velocity|alpha, velocity|alpha]``
(a block: names joined by ``|``); ``x0`` or ``x0[roll_rate]``; ``gust.U_ds``, ``gust.onset``;
``bias`` / ``bias[elevator]`` (actuator bias, added to the input after the limits);
``effectiveness`` / ``effectiveness[rudder]`` (loss of effectiveness: a factor on the B column,
nominal 1); ``gain.K`` / ``gain.K[pitch_rate]`` (a controller gain vector, entries per output);
``noise`` / ``noise[pitch_rate]`` (the standard deviation of the sensor noise on an output,
:mod:`risefly.noise`; nominal: the scenario's ``[noise] std``, else 0, so without a ``[noise]`` table
use mode ``replace`` or ``absolute``; a drawn negative value acts as its magnitude, the noise being
symmetric). Each run's noise realisation has its own seed, a hash of the run's drawn values and the
``[noise] seed`` (:func:`risefly.montecarlo.sweep.noise_seeds`): a run replayed alone in
``risefly simulate`` sees the same noise (to the two engines' rounding, :mod:`risefly.noise`).

Distributions (each variable is a function of one standard-normal z, so plain sampling and the
subset simulation of :mod:`risefly.montecarlo.rare` share one parameter space): ``uniform`` (lo, hi),
``normal`` (mean, std), ``truncnormal`` (mean, std, lo, hi), ``loguniform`` (lo, hi, 0 < lo).
Modes: ``relative`` value (1 + d), ``scale`` value d, ``absolute`` value + d, ``replace`` d.
In the ``relative`` and ``scale`` modes, zero entries of A and B are not varied (the model's
structure is kept, as in :mod:`risefly.studies.robustness`).

``[requirement]`` holds predicates on a run's metrics; a run passes when every one holds::

    [requirement]
    no_divergence = true
    worst_relative_rms_error = 0.1          # <= 0.1 (a number means a maximum)
    "max_abs_input.rudder" = { max = 0.52 }
    inputs_within_limits = true             # max |u_i| <= the plant's saturation limits
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import special, stats

from risefly.errors import InputError

DISTRIBUTIONS = ("uniform", "normal", "truncnormal", "loguniform")
MODES = ("relative", "scale", "absolute", "replace")
_TARGET = re.compile(r"^\s*([A-Za-z_][\w.]*)\s*(?:\[(.*)\])?\s*$")


@dataclass(frozen=True)
class Distribution:
    """A scalar distribution written as a transform of a standard-normal z.

    Parameters
    ----------
    kind : {"uniform", "normal", "truncnormal", "loguniform"}
    lo, hi : float
        Bounds (uniform, truncnormal, loguniform).
    mean, std : float
        Location and scale (normal, truncnormal).
    """

    kind: str
    lo: float = math.nan
    hi: float = math.nan
    mean: float = 0.0
    std: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in DISTRIBUTIONS:
            raise InputError(f"unknown distribution {self.kind!r}; use one of {', '.join(DISTRIBUTIONS)}")
        if self.kind in ("uniform", "truncnormal", "loguniform"):
            if not (math.isfinite(self.lo) and math.isfinite(self.hi)):
                raise InputError(f"distribution {self.kind} needs finite lo and hi")
            if self.lo > self.hi:
                raise InputError(f"distribution {self.kind}: lo = {self.lo:g} > hi = {self.hi:g}; swap them")
        if self.kind in ("normal", "truncnormal") and not (self.std > 0 and math.isfinite(self.std)):
            raise InputError(f"distribution {self.kind}: std must be positive, got {self.std:g}")
        if self.kind == "loguniform" and self.lo <= 0:
            raise InputError(f"distribution loguniform needs 0 < lo, got lo = {self.lo:g}")

    def from_normal(self, z: np.ndarray) -> np.ndarray:
        """Map standard-normal samples z to this distribution (inverse-CDF transform)."""
        if self.kind == "normal":
            return self.mean + self.std * z
        u = special.ndtr(z)
        if self.kind == "uniform":
            return self.lo + (self.hi - self.lo) * u
        if self.kind == "loguniform":
            a, b = math.log(self.lo), math.log(self.hi)
            return np.exp(a + (b - a) * u)
        a, b = (self.lo - self.mean) / self.std, (self.hi - self.mean) / self.std
        return stats.truncnorm.ppf(u, a, b, loc=self.mean, scale=self.std)


@dataclass(frozen=True)
class Variable:
    """One uncertain scalar: where it goes, how it is drawn, how it modifies the nominal value."""

    name: str
    kind: str  # "A", "B", "x0", "gust", "bias", "effectiveness", "gain", "noise"
    index: tuple[Any, ...]
    dist: Distribution
    mode: str
    nominal: float

    def apply(self, nominal: np.ndarray | float, d: np.ndarray) -> np.ndarray:
        """The perturbed value(s) from the nominal one and the draws d."""
        if self.mode == "relative":
            return nominal * (1.0 + d)
        if self.mode == "scale":
            return nominal * d
        if self.mode == "absolute":
            return nominal + d
        return np.asarray(d, dtype=float).copy()


@dataclass(frozen=True)
class Requirement:
    """A bound on one metric column (``max``, ``min``) or a flag (no divergence, limits)."""

    metric: str
    max: float = math.inf
    min: float = -math.inf


@dataclass
class UncertaintyModel:
    """The parsed ``[uncertainty]`` and ``[requirement]`` tables of a scenario.

    Attributes
    ----------
    variables : list of Variable
    draws : int
    seed : int
    requirements : list of Requirement
    no_divergence : bool
    inputs_within_limits : bool
    """

    variables: list[Variable]
    draws: int
    seed: int
    requirements: list[Requirement] = field(default_factory=list)
    no_divergence: bool = True
    inputs_within_limits: bool = False

    @property
    def names(self) -> list[str]:
        """Column names of the drawn variables."""
        return [v.name for v in self.variables]

    def values(self, Z: np.ndarray) -> np.ndarray:
        """The drawn values (runs, variables) from standard-normal samples Z of the same shape."""
        out = np.empty_like(Z)
        for j, var in enumerate(self.variables):
            out[:, j] = var.dist.from_normal(Z[:, j])
        return out


def perturbed_matrices(plant: Any, variables: Sequence[Variable], values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-run A (runs, n, n) and B (runs, n, m): the nominal ones with the A and B variables applied.

    ``values`` (runs, variables) are the drawn values (:meth:`UncertaintyModel.values`); variables of
    other kinds are ignored. The one place A and B draws become matrices (the batched sweep and the
    robustness studies' single-run plants).
    """
    R = values.shape[0]
    A = np.repeat(plant.A[None], R, axis=0)
    B = np.repeat(plant.B[None], R, axis=0)
    for j, v in enumerate(variables):
        if v.kind == "A":
            A[:, v.index[0], v.index[1]] = v.apply(plant.A[v.index], values[:, j])
        elif v.kind == "B":
            B[:, v.index[0], v.index[1]] = v.apply(plant.B[v.index], values[:, j])
    return A, B


def _names(spec: str, known: Sequence[str], what: str, target: str) -> list[int]:
    spec = spec.strip()
    if spec == "*":
        return list(range(len(known)))
    out = []
    for name in spec.split("|"):
        name = name.strip()
        if name not in known:
            raise InputError(f"uncertainty target {target!r}: unknown {what} {name!r}; known: {', '.join(known)}")
        out.append(known.index(name))
    return out


def _number(table: Mapping[str, Any], key: str, where: str, default: float = math.nan) -> float:
    val = table.get(key, default)
    if isinstance(val, bool) or not isinstance(val, int | float):
        raise InputError(f"{where}: {key} must be a number, got {val!r}")
    return float(val)


def _distribution(table: Mapping[str, Any], where: str) -> Distribution:
    kind = str(table.get("distribution", "uniform"))
    return Distribution(
        kind,
        lo=_number(table, "lo", where),
        hi=_number(table, "hi", where),
        mean=_number(table, "mean", where, 0.0),
        std=_number(table, "std", where, 1.0),
    )


def _expand(target: str, table: Mapping[str, Any], scenario: Any, where: str) -> list[Variable]:
    """The variables one ``[[uncertainty.parameter]]`` entry stands for."""
    plant = scenario.plant
    match = _TARGET.match(target)
    if not match:
        raise InputError(f"{where}: cannot read target {target!r}; write e.g. A, A[pitch_rate,velocity], gust.onset")
    base, idx = match.group(1), match.group(2)
    dists: list[Distribution] = []  # built after the target's names resolved, so those errors come first
    mode = str(table.get("mode", "relative"))
    if mode not in MODES:
        raise InputError(f"{where}: unknown mode {mode!r}; use one of {', '.join(MODES)}")
    keep_zero = mode in ("absolute", "replace")

    def var(name: str, kind: str, index: tuple[Any, ...], nominal: float) -> Variable:
        if not dists:
            try:
                dists.append(_distribution(table, where))
            except InputError as exc:
                raise InputError(f"{where} ({target}): {exc}") from None
        return Variable(name, kind, index, dists[0], mode, float(nominal))

    if base in ("A", "B"):
        M = plant.A if base == "A" else plant.B
        cols = plant.states if base == "A" else plant.inputs
        if idx is None:
            idx = "*,*"
        parts = idx.split(",")
        if len(parts) != 2:
            raise InputError(f"{where}: {base}[...] takes two indices (row, column), got {target!r}")
        rows = _names(parts[0], plant.states, "state", target)
        cs = _names(parts[1], cols, "state" if base == "A" else "input", target)
        out = [
            var(f"{base}[{plant.states[i]},{cols[j]}]", base, (i, j), M[i, j])
            for i in rows
            for j in cs
            if keep_zero or M[i, j] != 0.0
        ]
        if not out:
            raise InputError(f'{where}: {target!r} selects only zero entries; use mode = "absolute" to vary them')
        return out
    if base in ("x0", "bias", "effectiveness"):
        known = plant.states if base == "x0" else plant.inputs
        sel = range(len(known)) if idx is None else _names(idx, known, "state" if base == "x0" else "input", target)
        nominal = {"x0": scenario.x0, "bias": np.zeros(plant.m), "effectiveness": np.ones(plant.m)}[base]
        return [var(f"{base}[{known[i]}]", base, (i,), nominal[i]) for i in sel]
    if base in ("gust.U_ds", "gust.onset"):
        if plant.gust is None:
            raise InputError(f"{where}: plant {plant.name} has no gust to vary (target {target!r})")
        key = base.split(".")[1]
        return [var(base, "gust", (key,), getattr(plant.gust, key))]
    if base.startswith("gain."):
        gain = base[5:]
        gains = scenario.controller.gains()
        if gain not in gains:
            raise InputError(
                f"{where}: controller {scenario.controller.name} has no gain {gain!r}; known: {', '.join(gains)}"
            )
        value = np.atleast_1d(np.asarray(gains[gain], dtype=float))
        if value.ndim != 1:
            raise InputError(f"{where}: gain {gain!r} is a matrix; only scalar or per-output gains can be varied")
        labels = plant.outputs if value.size == plant.m else tuple(str(i) for i in range(value.size))
        sel = range(value.size) if idx is None else _names(idx, labels, "output", target)
        return [var(f"gain.{gain}[{labels[i]}]", "gain", (gain, i, value.size), value[i]) for i in sel]
    if base == "noise":
        noise = scenario.options.noise
        nominal = noise.std if noise is not None else np.zeros(plant.p)
        sel = range(plant.p) if idx is None else _names(idx, plant.outputs, "output", target)
        if mode in ("relative", "scale") and not any(nominal[i] for i in sel):
            raise InputError(
                f"{where}: {target!r} has nominal std 0 (no [noise] std for it), so mode {mode!r} keeps it 0; "
                'use mode = "replace" (the std drawn) or "absolute"'
            )
        return [var(f"noise[{plant.outputs[i]}]", "noise", (i,), nominal[i]) for i in sel]
    raise InputError(
        f"{where}: unknown parameter {base!r}; use A, B, x0, gust.U_ds, gust.onset, bias, effectiveness, "
        "noise or gain.NAME"
    )


def parse_uncertainty(data: Mapping[str, Any], scenario: Any) -> UncertaintyModel:
    """Parse the ``[uncertainty]`` and ``[requirement]`` tables of scenario data.

    Parameters
    ----------
    data : mapping
        The scenario's resolved data (``Scenario.data``).
    scenario : Scenario
        The nominal scenario (names, nominal values, the controller's gains).

    Returns
    -------
    UncertaintyModel
    """
    table = data.get("uncertainty")
    if not isinstance(table, Mapping):
        raise InputError("the scenario has no [uncertainty] table; add one (see risefly montecarlo --help)")
    table = dict(table)
    params = table.pop("parameter", [])
    draws = table.pop("draws", 1000)
    seed = table.pop("seed", 0)
    if table:
        raise InputError(f"[uncertainty]: unknown key(s) {', '.join(sorted(table))}; known: draws, seed, parameter")
    draws = check_draws(draws)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"[uncertainty] seed must be a non-negative integer, got {seed!r}")
    if isinstance(params, Mapping):
        params = [params]
    variables: list[Variable] = []
    for i, entry in enumerate(params):
        where = f"[[uncertainty.parameter]] #{i + 1}"
        if not isinstance(entry, Mapping) or "target" not in entry:
            raise InputError(f'{where} needs a target (e.g. target = "A")')
        unknown = set(entry) - {"target", "distribution", "lo", "hi", "mean", "std", "mode"}
        if unknown:
            raise InputError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
        variables.extend(_expand(str(entry["target"]), entry, scenario, where))
    names = [v.name for v in variables]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"[uncertainty]: {', '.join(dup)} drawn twice; give each entry once")
    model = UncertaintyModel(variables, draws, seed)
    _requirements(data.get("requirement", {}), model)
    return model


def check_draws(draws: Any) -> int:
    """Validate a number of draws (a positive integer)."""
    if isinstance(draws, bool) or not isinstance(draws, int | np.integer) or draws < 1:
        raise InputError(f"draws must be a positive integer, got {draws!r}")
    return int(draws)


def _requirements(table: Any, model: UncertaintyModel, prefix: str = "") -> None:
    if not isinstance(table, Mapping):
        raise InputError("[requirement] must be a table of metric = bound entries")
    for key, val in table.items():
        key = f"{prefix}{key}"
        if isinstance(val, Mapping) and val and not set(val) & {"max", "min"}:
            _requirements(val, model, f"{key}.")  # rms_error.pitch_rate written as a dotted key
            continue
        if key in ("no_divergence", "inputs_within_limits"):
            if not isinstance(val, bool):
                raise InputError(f"[requirement] {key} must be true or false")
            setattr(model, key, val)
            continue
        if isinstance(val, Mapping):
            unknown = set(val) - {"max", "min"}
            if unknown or not val:
                raise InputError(f"[requirement] {key}: give max and/or min, got {', '.join(sorted(val)) or 'nothing'}")
            req = Requirement(
                key, _number(val, "max", f"[requirement] {key}", math.inf), _number(val, "min", key, -math.inf)
            )
        else:
            req = Requirement(key, _number({"max": val}, "max", f"[requirement] {key}"))
        model.requirements.append(req)


def check_requirements(model: UncertaintyModel, columns: Sequence[str]) -> None:
    """Check that every requirement names a metric column (one-line error otherwise)."""
    for req in model.requirements:
        if req.metric not in columns:
            known = ", ".join(c for c in columns if not c.startswith(("A[", "B[")))
            raise InputError(f"[requirement]: unknown metric {req.metric!r}; known: {known}")
