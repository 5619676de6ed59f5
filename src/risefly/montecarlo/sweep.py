"""One Monte Carlo sweep: the nominal scenario, its uncertainty, and the evaluation of drawn runs.

A :class:`Sweep` is built from plain data (scenario source, overrides, controller name), so a Dask
worker rebuilds exactly the driver's sweep from a few hundred bytes. Chunk ``c`` of a sweep draws
its standard-normal samples from ``SeedSequence(seed, spawn_key=(c,))``: the rows of a chunk do
not depend on how many workers there are or on the order chunks finish in.
"""

from __future__ import annotations

import hashlib
import inspect
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from risefly.controllers.dispatch import kind_tag
from risefly.engine.plant_arrays import plant_arrays
from risefly.errors import InputError
from risefly.metrics import SS_WINDOW_S
from risefly.montecarlo.batched import (
    GUST_SHAPE,
    LANES,
    BatchLaw,
    BatchOptions,
    BatchPlant,
    raw_width,
    reference_signals,
    reference_trajectory,
    run_batch,
)
from risefly.montecarlo.lanegen import lanes_for
from risefly.montecarlo.uncertainty import (
    UncertaintyModel,
    check_requirements,
    parse_uncertainty,
    perturbed_matrices,
)
from risefly.scenario import Scenario, build_controller, load_scenario

#: Smallest chunk the runner accepts (scheduler overhead stays below 0.1 % of the work).
MIN_CHUNK = 1000


@dataclass(frozen=True)
class SweepSpec:
    """Everything needed to rebuild a sweep anywhere (picklable, small).

    Parameters
    ----------
    scenario : str
        Shipped scenario name or TOML path.
    controller : str or None
        Controller to fly (None: the scenario's own).
    overrides : dict
        Scenario overrides (as ``risefly simulate`` flags give them).
    draws, seed : int or None
        Override the ``[uncertainty]`` table's draws and seed.
    chunk_size : int
        Runs per chunk (>= :data:`MIN_CHUNK`, except a sweep smaller than one chunk).
    """

    scenario: str
    controller: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    draws: int | None = None
    seed: int | None = None
    chunk_size: int = 2000


def _metric_names(outputs: tuple[str, ...], inputs: tuple[str, ...]) -> list[str]:
    cols = []
    for key in ("rms_error", "ss_error", "std_error", "mse"):
        cols += [f"{key}.{o}" for o in outputs]
    for key in ("rms_input", "std_input", "max_abs_input"):
        cols += [f"{key}.{i}" for i in inputs]
    return [*cols, "J", "mse_mean", "worst_relative_rms_error", "samples"]


def chunk_normals(seed: int, c: int, rows: int, variables: int) -> np.ndarray:
    """Standard-normal samples (rows, variables) of chunk ``c``: ``SeedSequence(seed, spawn_key=(c,))``."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(c,)))
    return rng.standard_normal((rows, variables))


def noise_seeds(values: np.ndarray, base: int) -> np.ndarray:
    """Each run's sensor-noise seed: BLAKE2b of its drawn values and ``base`` (the ``[noise] seed``), 63 bits.

    A function of the run's own draw, not of its position in the sweep: the run replayed alone,
    or drawn again by the subset simulation's chains, sees the same noise.
    """
    key = int(base).to_bytes(8, "little")
    rows = np.ascontiguousarray(values, dtype=float)
    return np.array(
        [int.from_bytes(hashlib.blake2b(key + row.tobytes(), digest_size=8).digest(), "little") >> 1 for row in rows],
        dtype=np.int64,
    )


class Sweep:
    """A sweep ready to evaluate: nominal scenario, uncertainty model, shared reference trajectory.

    Parameters
    ----------
    spec : SweepSpec
    """

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec
        overrides = dict(spec.overrides)
        if spec.controller:
            overrides["controller"] = {**overrides.get("controller", {}), "name": spec.controller}
        sc = load_scenario(spec.scenario, overrides)
        self.scenario: Scenario = sc
        self.model: UncertaintyModel = parse_uncertainty(sc.data, sc)
        if spec.draws is not None:
            self.model.draws = spec.draws
        if spec.seed is not None:
            self.model.seed = spec.seed
        if spec.chunk_size < MIN_CHUNK:
            raise InputError(f"chunk size must be at least {MIN_CHUNK} runs, got {spec.chunk_size}")
        plant, opt = sc.plant, sc.options
        if plant.extra_f is not None:
            raise InputError(f"{plant.name}: a Python extra_f cannot run in the batched engine")
        self.n, self.m = plant.n, plant.m
        kinds = {v.kind for v in self.model.variables}
        # sparsity pattern: the nominal non-zeros plus every entry a draw may make non-zero
        maskA = plant.A != 0.0
        maskB = plant.B != 0.0
        for v in self.model.variables:
            if v.kind == "A":
                maskA[v.index] = True
            elif v.kind == "B":
                maskB[v.index] = True
        self.Ar, self.Ac = (a.astype(np.int64) for a in np.nonzero(maskA))
        self.Br, self.Bc = (a.astype(np.int64) for a in np.nonzero(maskB))
        if opt.disturbance is not None and "bias" in kinds:
            raise InputError(
                "an actuator bias is applied as an additive x' term and the scenario already has a [disturbance]; "
                "remove one of them"
            )
        if opt.limits is None and self.model.inputs_within_limits:
            raise InputError("[requirement] inputs_within_limits needs limits: set [limits] apply = true")
        ctrl = sc.controller
        self.reads_ref = bool(ctrl.reads & {"x_m", "x"})
        self.xm, self.ym, um_table = reference_trajectory(sc.reference, ctrl, opt, self.n, self.m, plant.C)
        per = opt.substeps if opt.integrator == "euler" else 2 * opt.substeps
        self.sig = (
            reference_signals(
                self.xm,
                sc.reference.A_m,
                sc.reference.B_m,
                um_table,
                per,
                ctrl.reads_second_derivative,
                1.0 / opt.dt,
            )
            if self.reads_ref
            else np.zeros((self.ym.shape[0], 0))
        )
        N = opt.n_steps + 1
        t = np.arange(N) * opt.dt
        self.k_tail = int(np.argmax(t >= t[-1] - SS_WINDOW_S + 0.5 * opt.dt))
        self.rms_reference = np.sqrt(np.mean(self.ym**2, axis=0))
        self.metric_names = _metric_names(plant.outputs, plant.inputs)
        check_requirements(self.model, self.metric_names)
        self._ctrl_params = ctrl.params()
        self._ctrl_state = ctrl.initial_state()
        self._gain_vars = [(j, v) for j, v in enumerate(self.model.variables) if v.kind == "gain"]
        # D of the nominal model is written into a drawn run's [controller] table when the class takes it
        takes_D = "D" in inspect.signature(type(ctrl).__init__).parameters
        self._D = getattr(ctrl, "D", None) if takes_D else None

    # -- chunks -----------------------------------------------------------------------------
    @property
    def draws(self) -> int:
        """Number of runs in the sweep."""
        return self.model.draws

    @property
    def n_chunks(self) -> int:
        """Number of chunks."""
        return max(1, math.ceil(self.draws / self.spec.chunk_size))

    def chunk_rows(self, c: int) -> tuple[int, int]:
        """(first run index, number of runs) of chunk ``c``."""
        first = c * self.spec.chunk_size
        return first, min(self.spec.chunk_size, self.draws - first)

    def chunk_normals(self, c: int) -> np.ndarray:
        """The standard-normal samples of chunk ``c``, shape (runs, variables)."""
        _, rows = self.chunk_rows(c)
        return chunk_normals(self.model.seed, c, rows, len(self.model.variables))

    # -- evaluation -------------------------------------------------------------------------
    def perturbed(self, values: np.ndarray) -> dict[str, np.ndarray]:
        """Per-run A, B, x0, gust parameters, bias vectors and sensor noise (std, seed) from drawn values."""
        sc, plant = self.scenario, self.scenario.plant
        R = values.shape[0]
        A, B = perturbed_matrices(plant, self.model.variables, values)
        x0 = np.repeat(sc.x0[None], R, axis=0)
        cp = plant_arrays(plant)
        gpar = np.repeat(cp.gust_params[None], R, axis=0)
        eff = np.ones((R, self.m))
        bias = np.zeros((R, self.m))
        noise = sc.options.noise
        nstd = np.repeat((noise.std if noise is not None else np.zeros(plant.p))[None], R, axis=0)
        for j, v in enumerate(self.model.variables):
            d = values[:, j]
            if v.kind == "x0":
                x0[:, v.index[0]] = v.apply(sc.x0[v.index[0]], d)
            elif v.kind == "gust":
                col = 1 if v.index[0] == "U_ds" else 4
                gpar[:, col] = v.apply(v.nominal, d)
            elif v.kind == "effectiveness":
                eff[:, v.index[0]] = v.apply(1.0, d)
            elif v.kind == "bias":
                bias[:, v.index[0]] = v.apply(0.0, d)
            elif v.kind == "noise":  # the noise is symmetric: a negative draw acts as its magnitude
                nstd[:, v.index[0]] = np.abs(v.apply(v.nominal, d))
        B = B * eff[:, None, :]
        seed = noise.seed if noise is not None else 0
        nseed = noise_seeds(values, seed) if np.any(nstd != 0.0) else np.zeros(R, np.int64)
        return {"A": A, "B": B, "x0": x0, "gust": gpar, "bias": bias, "noise_std": nstd, "noise_seed": nseed}

    def controller_rows(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-run controller parameters and initial states (one controller built per run if gains vary)."""
        R = values.shape[0]
        if not self._gain_vars:
            return np.repeat(self._ctrl_params[None], R, axis=0), np.repeat(self._ctrl_state[None], R, axis=0)
        P = np.empty((R, self._ctrl_params.size))
        for r in range(R):
            P[r] = self.controller_for(values[r]).params()
        return P, np.repeat(self._ctrl_state[None], R, axis=0)

    def controller_spec(self, row: np.ndarray) -> dict[str, Any]:
        """The ``[controller]`` table of one run (drawn gains written in, D of the nominal model)."""
        sc = self.scenario
        spec = dict(sc.data.get("controller", {}))
        name = str(spec.get("name", "robust"))
        sub = spec.get(name) if isinstance(spec.get(name), dict) else None
        gains = {k: np.array(v, dtype=float) for k, v in sc.controller.gains().items()}
        for j, v in self._gain_vars:
            gain, i, size = v.index
            vec = np.atleast_1d(gains[gain]).astype(float)
            vec[i] = v.apply(v.nominal, row[j])
            gains[gain] = vec
        target = dict(sub) if sub is not None else spec
        for gain, val in gains.items():
            if any(v.index[0] == gain for _, v in self._gain_vars):
                target[gain] = val.tolist() if val.size > 1 else float(val[0])
        if sub is not None:
            spec[name] = target
        else:
            spec = target
        if self._D is not None:
            spec["D"] = np.asarray(self._D, dtype=float).tolist()
        return spec

    def controller_for(self, row: np.ndarray) -> Any:
        """The controller of one run (designed on the nominal plant)."""
        return build_controller(self.controller_spec(row), self.scenario.plant)

    def evaluate(self, values: np.ndarray, threads: int = 1) -> dict[str, np.ndarray]:
        """Run the drawn runs (rows of ``values``) in the batched engine; metric columns by name.

        Parameters
        ----------
        values : ndarray, shape (runs, variables)
        threads : int
            Threads sharing the runs (the kernel releases the GIL).
        """
        sc, opt = self.scenario, self.scenario.options
        pert = self.perturbed(values)
        R = values.shape[0]
        cparams, cstate = self.controller_rows(values)
        Avals = np.ascontiguousarray(pert["A"][:, self.Ar, self.Ac])
        Bvals = np.ascontiguousarray(pert["B"][:, self.Br, self.Bc])
        if opt.disturbance is not None:
            d = opt.disturbance
            dvec = np.repeat(d.vector[None], R, axis=0)
            dwin = np.array([d.start, d.stop, 1.0])
        elif np.any(pert["bias"] != 0.0):
            dvec = np.einsum("rij,rj->ri", pert["B"], pert["bias"])
            dwin = np.array([0.0, math.inf, 1.0])
        else:
            dvec = np.zeros((R, self.n))
            dwin = np.array([0.0, 0.0, 0.0])
        cp = plant_arrays(sc.plant)
        m = self.m
        if opt.limits is None:
            limits = (False, np.full(m, np.inf), np.full(m, np.inf))
        else:
            limits = (True, opt.limits.saturation, opt.limits.rate)
        raw = np.empty((R, raw_width(m)))
        ctrl = sc.controller
        _same_structure(type(ctrl), ctrl.dims(), cparams)
        law = BatchLaw(kind_tag(ctrl.kind), cparams, cstate, lanes_for(type(ctrl)).scratch_rows)
        shape = pert["gust"][:, GUST_SHAPE]
        if np.any(shape != shape[:1]):
            raise ValueError("the runs of a batch differ in the gust's shape; only U_ds and the onset may vary")
        plant = BatchPlant(Avals, self.Ar, self.Ac, Bvals, self.Br, self.Bc, sc.plant.C,
                           (cp.nl_state, cp.nl_of, cp.nl_function, cp.nl_coefficient), cp.gust_vector,
                           np.ascontiguousarray(pert["gust"]), dvec, dwin, np.ascontiguousarray(pert["noise_std"]),
                           pert["noise_seed"], np.ascontiguousarray(pert["x0"]))  # fmt: skip
        options = BatchOptions(self.ym, self.sig, limits, opt.integrator == "rk4", opt.dt, int(opt.substeps),
                               opt.n_steps, opt.divergence_bound, self.k_tail)  # fmt: skip
        per_run = ("Avals", "Bvals", "gpar", "dvec", "nstd", "nseed", "x0")

        def block(lo: int, hi: int) -> None:
            rows = plant._replace(**{f: getattr(plant, f)[lo:hi] for f in per_run})
            run_batch(rows, law._replace(params=cparams[lo:hi], state0=cstate[lo:hi]), options, raw[lo:hi])

        threads = max(1, min(threads, math.ceil(R / LANES)))
        if threads == 1:
            block(0, R)
        else:
            from concurrent.futures import ThreadPoolExecutor

            edges = np.linspace(0, R // LANES, threads + 1).astype(int) * LANES
            edges[-1] = R
            with ThreadPoolExecutor(threads) as pool:
                list(pool.map(lambda k: block(edges[k], edges[k + 1]), range(threads)))
        return self.finish(raw)

    def finish(self, raw: np.ndarray) -> dict[str, np.ndarray]:
        """Metric columns from the kernel's raw per-run sums (Welford's means and squared deviations)."""
        sc, m = self.scenario, self.m
        outs, ins = sc.plant.outputs, sc.plant.inputs
        N = raw[:, 6 * m]
        status = raw[:, 6 * m + 1].astype(np.int64)
        n_tail = np.maximum(N - self.k_tail, 0)
        cols: dict[str, np.ndarray] = {}
        with np.errstate(invalid="ignore", divide="ignore"):
            var_e = raw[:, m : 2 * m] / N[:, None]
            mse = var_e + raw[:, :m] ** 2  # mean of e^2 = M2/N + mean^2: two non-negative terms
            ss = raw[:, 2 * m : 3 * m] / n_tail[:, None]
            var_u = raw[:, 4 * m : 5 * m] / N[:, None]
            mu2 = var_u + raw[:, 3 * m : 4 * m] ** 2
            rms_e = np.sqrt(mse)
            ref = np.where(self.rms_reference > 0.0, self.rms_reference, 1.0)
            worst = np.max(rms_e / ref, axis=1)
        for j, o in enumerate(outs):
            cols[f"rms_error.{o}"] = rms_e[:, j]
            cols[f"ss_error.{o}"] = ss[:, j]
            cols[f"std_error.{o}"] = np.sqrt(var_e[:, j])
            cols[f"mse.{o}"] = mse[:, j]
        for j, i in enumerate(ins):
            cols[f"rms_input.{i}"] = np.sqrt(mu2[:, j])
            cols[f"std_input.{i}"] = np.sqrt(var_u[:, j])
            cols[f"max_abs_input.{i}"] = raw[:, 5 * m + j]
        # J of (4.7)-(4.8) from the sums of squares, as the single-run engine forms it (diagonal Q, R)
        J = N * (np.sum(mse * np.diag(sc.Q), axis=1) + np.sum(mu2 * np.diag(sc.R), axis=1))
        cols["J"] = 0.5 * sc.options.dt * J
        cols["mse_mean"] = np.mean(mse, axis=1)
        cols["worst_relative_rms_error"] = np.where(status == 0, worst, np.inf)
        cols["samples"] = N.astype(np.int64)
        cols["diverged"] = status != 0
        cols["score"] = self.score(cols)
        cols["passed"] = cols["score"] <= 0.0
        return cols

    def score(self, cols: dict[str, np.ndarray]) -> np.ndarray:
        """The failure margin g of every run: g > 0 fails (the level function of subset simulation).

        g = max over the requirements of the relative exceedance (value - bound) / |bound| (plain
        value - bound for a zero bound); +inf for a diverged run when divergence is not allowed.
        """
        R = cols["samples"].shape[0]
        g = np.full(R, -np.inf)

        def over(value: np.ndarray, bound: float) -> np.ndarray:
            scale = abs(bound) if bound != 0.0 else 1.0
            return (value - bound) / scale

        for req in self.model.requirements:
            v = cols[req.metric].astype(float)
            if math.isfinite(req.max):
                g = np.fmax(g, np.where(np.isnan(v), np.inf, over(v, req.max)))
            if math.isfinite(req.min):
                g = np.fmax(g, np.where(np.isnan(v), np.inf, -over(v, req.min)))
        lim = self.scenario.options.limits
        if self.model.inputs_within_limits and lim is not None:
            for j, i in enumerate(self.scenario.plant.inputs):
                g = np.fmax(g, over(cols[f"max_abs_input.{i}"], float(lim.saturation[j])))
        if self.model.no_divergence:
            g = np.where(cols["diverged"], np.inf, g)
        if not self.model.requirements and not self.model.no_divergence and not self.model.inputs_within_limits:
            g = np.zeros(R) - 1.0
        return g

    def warm_up(self) -> None:
        """Compile (or load from the cache) the kernel for this controller: one tiny batch."""
        self.evaluate(self.model.values(np.zeros((1, len(self.model.variables)))))

    def chunk_table(self, c: int, threads: int = 1) -> dict[str, np.ndarray]:
        """Columns of chunk ``c``: run index, chunk, drawn values, metrics, pass/fail, status."""
        first, rows = self.chunk_rows(c)
        Z = self.chunk_normals(c)
        values = self.model.values(Z)
        cols: dict[str, np.ndarray] = {
            "run": np.arange(first, first + rows, dtype=np.int64),
            "chunk": np.full(rows, c, dtype=np.int64),
        }
        for j, name in enumerate(self.model.names):
            cols[name] = values[:, j]
        cols.update(self.evaluate(values, threads))
        cols["status"] = np.where(cols.pop("diverged"), "diverged", "ok")
        return cols

    def scenario_data(self, row: np.ndarray) -> dict[str, Any]:
        """Scenario data that replays one drawn run in ``risefly simulate`` (design model kept).

        The drawn A and B go to ``[true_plant]`` (so the controller is designed on the nominal
        plant exactly as in the sweep), x0, the gust, the gains and an actuator bias (as a
        ``[disturbance]`` B b on from t = 0) and the sensor noise (std and the run's own seed) to
        their own keys. Floats are written with ``repr``:
        the file reconstructs every bit.
        """
        sc = self.scenario
        pert = self.perturbed(row[None, :])
        data = {k: v for k, v in sc.data.items() if k not in ("uncertainty", "true_plant")}
        data["true_plant"] = {"A": pert["A"][0].tolist(), "B": pert["B"][0].tolist()}
        data["x0"] = pert["x0"][0].tolist()
        gust = {v.index[0]: float(pert["gust"][0, 1 if v.index[0] == "U_ds" else 4]) for v in self._gust_vars()}
        if gust:
            data["gust"] = {**dict(data.get("gust", {})), **gust}
        if self._gain_vars:
            data["controller"] = {"name": sc.controller.name, **self._flat_controller(row)}
        if np.any(pert["noise_std"] != 0.0) or "noise" in data:  # the run's own (a drawn 0 replaces the nominal)
            data["noise"] = {"std": pert["noise_std"][0].tolist(), "seed": int(pert["noise_seed"][0])}
        if np.any(pert["bias"] != 0.0):
            vec = pert["B"][0] @ pert["bias"][0]
            data["disturbance"] = {
                "start": 0.0,
                "stop": math.inf,
                "states": {s: float(vec[i]) for i, s in enumerate(sc.plant.states)},
            }
        return data

    def _gust_vars(self) -> list[Any]:
        return [v for v in self.model.variables if v.kind == "gust"]

    def _flat_controller(self, row: np.ndarray) -> dict[str, Any]:
        spec = self.controller_spec(row)
        name = self.scenario.controller.name
        flat = {k: v for k, v in spec.items() if not isinstance(v, dict) and k != "name"}
        if isinstance(spec.get(name), dict):
            flat.update(spec[name])
        return flat


def _same_structure(cls: Any, dims: dict[str, int], cparams: np.ndarray) -> None:
    """Refuse a batch whose runs differ in a field the law's layout declares structure (read from lane 0)."""
    slices = cls.param_layout.slices({**dims, **_stored_dims(cls, dims, cparams[0])})
    for name in sorted(cls.param_layout.structural()):
        part = cparams[:, slices[name]]
        if part.shape[0] > 1 and not np.all(part == part[0]):
            raise InputError(f"controller {cls.name}: the runs of a batch differ in {name!r}, which its layout "
                             "declares the same in every run (structure); keep it out of the drawn gains")  # fmt: skip


def _stored_dims(cls: Any, dims: dict[str, int], row: np.ndarray) -> dict[str, int]:
    """The dimensions a parameter vector stores (its dimension fields), read from one run's row."""
    out: dict[str, int] = {}
    fields = cls.param_layout.unpack(row, dims)._asdict()
    for f in cls.param_layout.fields:
        if f.dim:
            out[f.name] = int(fields[f.name])
    return out
