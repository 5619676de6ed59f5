"""Python front end of the compiled engine: validate, pre-sample, run :func:`run_loop`, wrap the record."""

from __future__ import annotations

import math
import os
import time
from contextlib import nullcontext
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from risefly.actuators import ActuatorLimits
from risefly.controllers.base import Controller
from risefly.controllers.dispatch import kind_tag
from risefly.disturbances import Disturbance
from risefly.engine.kernel import (
    RECORD_ROW,
    STREAM,
    LoopLaw,
    LoopOptions,
    LoopPlant,
    LoopReference,
    LoopSpan,
    run_loop,
)
from risefly.engine.plant_arrays import plant_arrays
from risefly.engine.watch import Watch
from risefly.errors import InputError
from risefly.metrics import BLOCK, SS_WINDOW_S
from risefly.models.plant import Plant
from risefly.noise import SensorNoise
from risefly.record import SimulationRecord
from risefly.reference import ReferenceModel
from risefly.validation import as_vector, positive_scalar

INTEGRATORS = ("euler", "rk4")


@dataclass(frozen=True)
class SimOptions:
    """Fixed-step simulation settings.

    Parameters
    ----------
    horizon : float
        Final time [s].
    dt : float
        Controller sample time [s] (zero-order hold on u).
    integrator : {"euler", "rk4"}
        Plant integration method (``euler`` as the thesis' Simulink runs).
    substeps : int
        Integration steps per controller sample.
    limits : ActuatorLimits or None
        Applied actuator limits (None: thesis-reproduction mode, no limits).
    disturbance : Disturbance or None
        Additive disturbance on x'.
    divergence_bound : float
        |x_i| or |u_i| beyond this stops the run as diverged.
    record_every : int
        Record every k-th sample only (the metrics still see every sample, streamed in the loop).
    record : bool
        False: no time series at all, metrics only; memory then does not grow with the horizon.
    noise : SensorNoise or None
        White Gaussian noise on the measured outputs (:mod:`risefly.noise`): the controller sees
        it, the record and the metrics keep the true output C x.
    """

    horizon: float = 10.0
    dt: float = 1e-3
    integrator: str = "euler"
    substeps: int = 1
    limits: ActuatorLimits | None = None
    disturbance: Disturbance | None = None
    divergence_bound: float = 1e8
    record_every: int = 1
    record: bool = True
    noise: SensorNoise | None = None

    def __post_init__(self) -> None:
        positive_scalar(self.horizon, "horizon")
        positive_scalar(self.dt, "dt")
        positive_scalar(self.divergence_bound, "divergence_bound")
        if self.integrator not in INTEGRATORS:
            raise InputError(f"unknown integrator {self.integrator!r}; use one of {', '.join(INTEGRATORS)}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise InputError(f"substeps must be a positive integer, got {self.substeps!r}")
        if int(self.record_every) != self.record_every or self.record_every < 1:
            raise InputError(f"record_every must be a positive integer, got {self.record_every!r}")
        if self.dt > self.horizon:
            raise InputError(f"dt ({self.dt:g} s) is longer than the horizon ({self.horizon:g} s)")

    @property
    def streams(self) -> bool:
        """Whether the metrics are accumulated in the loop (the record misses samples)."""
        return not self.record or self.record_every > 1

    @property
    def n_steps(self) -> int:
        """Number of controller samples after t = 0."""
        return int(round(self.horizon / self.dt))

    @property
    def rows_per_sample(self) -> int:
        """Rows of the u_m table per controller sample (see :func:`run_loop`)."""
        return self.substeps if self.integrator == "euler" else 2 * self.substeps

    def input_times(self, first: int = 0, last: int | None = None) -> np.ndarray:
        """Times of u_m table rows ``first..last`` (default all) at which the integrator reads u_m."""
        per = self.rows_per_sample
        stop = self.n_steps * per if last is None else last
        return np.arange(first, stop + 1) * (self.dt / per)


#: Samples per call of the compiled loop: bounds the u_m table whatever the horizon.
CHUNK_SAMPLES = 1 << 16


#: Records below this size (bytes) are not checked: reading /proc/meminfo costs 0.2 ms per run
#: (measured), 10 % of a 10 s Osprey run, and a machine without 64 MB to spare runs nothing anyway.
SMALL_RECORD = 1 << 26


def record_fits(rows: int, columns: int) -> None:
    """Refuse, before the run, a record that would not fit in the memory available now."""
    need = rows * columns * 8
    if need < SMALL_RECORD:
        return
    try:
        with open("/proc/meminfo") as fh:
            avail = next(int(line.split()[1]) * 1024 for line in fh if line.startswith("MemAvailable:"))
    except (OSError, StopIteration, ValueError):
        avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    if need > 0.8 * avail:
        raise InputError(
            f"the record of {rows} samples x {columns} signals needs {need / 1e9:.3g} GB, more than the "
            f"{avail / 1e9:.3g} GB available; record every k-th sample (--record-every) or none (metrics only)"
        )


def check_loop(plant: Plant, controller: Controller, reference: ReferenceModel, x0: np.ndarray) -> np.ndarray:
    """Check that plant, controller, reference and x0 fit together; returns x0 as a vector."""
    reference.check_plant(plant)
    if plant.p != plant.m:
        raise InputError(f"plant {plant.name} has {plant.p} outputs and {plant.m} inputs; they must be equal")
    if controller.m != plant.m:
        raise InputError(f"controller is sized for {controller.m} outputs, plant {plant.name} has {plant.m}")
    return as_vector(x0, f"x0 (initial state of {plant.name}: {', '.join(plant.states)})", plant.n)


def build_record(
    plant: Plant,
    dt: float,
    t: np.ndarray,
    series: dict[str, np.ndarray],
    elapsed: float,
    meta: dict,
    status: int,
    index: int,
    t_last: float | None = None,
) -> SimulationRecord:
    """Wrap sampled series (``x, x_m, y, y_m, u, u_cmd``) as a record; marks a divergence.

    ``status`` and ``index`` are the loop's codes (0 finished, 1 a state, 2 an input diverged);
    ``t_last`` the time of the last sample run (default: the last recorded one).
    """
    rec = SimulationRecord(
        t=t,
        **series,
        dt=dt,
        states=plant.states,
        inputs=plant.inputs,
        outputs=plant.outputs,
        state_units=plant.state_units,
        input_units=plant.input_units,
        output_units=plant.output_units,
        simulate_s=elapsed,
        meta={"plant": plant.name, **meta},
    )
    if status != 0:
        rec.status = "diverged"
        rec.failure = failure_message(rec, status, index, t_last)
    return rec


def failure_message(record: SimulationRecord, status: int, index: int, t_last: float | None = None) -> str:
    """One line saying when and where a run diverged (``t_last``: time of the last sample run)."""
    t_k = record.t[-1] if t_last is None else t_last
    if status == 1:  # the state after integrating from the last sample
        step = record.dt if t_last is None else record.meta.get("sample_dt", record.dt)
        return f"diverged at t = {t_k + step:.4g} s: state {record.states[index]} became non-finite or exploded"
    return f"diverged at t = {t_k:.4g} s: input {record.inputs[index]} became non-finite or exploded"


def simulate(
    plant: Plant,
    controller: Controller,
    reference: ReferenceModel,
    x0: object,
    options: SimOptions | None = None,
    *,
    progress: bool | TextIO = False,
    interruptible: bool = False,
) -> SimulationRecord:
    """Simulate the sampled-data closed loop in the compiled engine.

    The controller runs at t_k = k dt on y(t_k) and y_m(t_k), its output is held over
    [t_k, t_k + dt) while the plant (2.1) and the reference model (3.1) are integrated with the
    chosen fixed-step method. Deterministic: same inputs, same bits.

    Parameters
    ----------
    plant : Plant
    controller : Controller
    reference : ReferenceModel
    x0 : array_like, shape (n,)
        Initial plant state.
    options : SimOptions, optional
    progress : bool or text stream
        Show a progress bar (simulated seconds, ETA) on stderr, or on the stream given, when the
        run is predicted to take more than :data:`risefly.engine.watch.PROGRESS_AFTER_S` of wall
        time (predicted from the chunks run so far). Default: no bar.
    interruptible : bool
        While the loop runs (compilation aside), a SIGINT or SIGTERM ends the run at the next
        chunk boundary, about :data:`risefly.engine.watch.CHUNK_WALL_S` away whatever the cost
        per sample, instead of raising (SIGINT) or terminating (SIGTERM); the record then holds
        what was run (main thread only, see :func:`risefly.interrupt.deferred`).

    Returns
    -------
    SimulationRecord
        ``status == "diverged"`` (with ``failure`` set) if the run left the bounded region; the
        record then holds every sample up to the failure. ``status == "interrupted"`` (with
        ``failure`` and ``meta["signal"]`` set) if a signal stopped an interruptible run; its record
        and its streamed metrics then cover ``meta["samples"]`` samples.
    """
    opt = options or SimOptions()
    x0v = check_loop(plant, controller, reference, x0)
    cp = plant_arrays(plant)
    if opt.limits is not None and opt.limits.saturation.size != plant.m:
        raise InputError(f"actuator limits have {opt.limits.saturation.size} entries, plant has {plant.m} inputs")
    dist = opt.disturbance
    if dist is not None and dist.vector.size != plant.n:
        raise InputError(f"disturbance vector has {dist.vector.size} entries, plant has {plant.n} states")
    if opt.noise is not None and opt.noise.std.size != plant.p:
        raise InputError(f"noise std has {opt.noise.std.size} entries, plant has {plant.p} outputs")
    N = opt.n_steps + 1
    n, m = plant.n, plant.m
    dims = {"n": n, "m": m}
    columns = RECORD_ROW.slices(dims)
    every = int(opt.record_every)
    rows = (N - 1) // every + 1 if opt.record else 0
    record_fits(rows, RECORD_ROW.size(dims))
    R = np.empty((rows, RECORD_ROW.size(dims)))
    # gust and limits are runtime flags, the disturbance, signals and stream type-level options (engine.kernel)
    if opt.limits is None:
        limits = (False, np.full(m, np.inf), np.full(m, np.inf))
    else:
        limits = (True, opt.limits.saturation, opt.limits.rate)
    nl = (cp.nl_state, cp.nl_of, cp.nl_function, cp.nl_coefficient)
    sensor = (np.zeros(m), 0) if opt.noise is None else opt.noise.kernel_argument()
    plant_arg = LoopPlant(cp.A, cp.B, cp.C, nl, (cp.gust_vector, cp.gust_params), sensor)
    dist_arg = None if dist is None else (dist.vector, np.array([dist.start, dist.stop]))
    signals = np.empty(0) if controller.reads & {"x_m", "x"} else None
    tag, params, second = kind_tag(controller.kind), controller.params(), controller.reads_second_derivative
    per = opt.rows_per_sample
    ring = int(math.ceil(SS_WINDOW_S / opt.dt)) + 2  # the steady-state window's samples, and a margin
    ring = -(-ring // BLOCK) * BLOCK  # whole blocks: the loop folds a block before the ring wraps

    def new_stream() -> tuple | None:
        if not opt.streams:
            return None
        acc, block = np.zeros(STREAM.size({"m": m})), np.zeros((3 * m, BLOCK))
        return (acc, np.full(ring, -np.inf), np.zeros((m, ring)), block, opt.dt)

    def options_for(k0, k1, base):
        """The options argument of samples k0..k1, u_m row r at table row r - base."""
        return LoopOptions(opt.integrator == "rk4", opt.dt, int(opt.substeps), opt.divergence_bound, limits,
                           LoopSpan(k0, k1, N - 1, base, every))  # fmt: skip

    def chunk(k0, k1):
        """The reference and options arguments of samples k0..k1 (u_m sampled for them)."""
        base = max(k0 - 1, 0) * per  # the previous sample's row too (u_m' by backward difference)
        top = min((k1 + 1) * per, opt.n_steps * per)
        um = reference.sample_grid(base, top, opt.dt / per)  # = sample_inputs(opt.input_times(base, top))
        return LoopReference(reference.A_m, reference.B_m, um), options_for(k0, k1, base)

    def run(cstate, record, stream, carry, k0, k1, prepared=None):
        reference_arg, options_arg = prepared or chunk(k0, k1)
        return run_loop(plant_arg, dist_arg, reference_arg, LoopLaw(tag, params, cstate, second), signals,
                        options_arg, record, stream, carry)  # fmt: skip

    def new_carry() -> np.ndarray:
        return np.concatenate((x0v, reference.x_m0, np.zeros(m), [0.0]))

    # a watched run (progress or signals) goes in chunks sized from their wall time, the others in full chunks
    watch = None
    if progress or interruptible:
        watch = Watch(N, opt.dt, CHUNK_SAMPLES, progress, interruptible, f"{controller.name} on {plant.name}")
    size = CHUNK_SAMPLES if watch is None else watch.first
    # the first full chunk's u_m before the clock starts, as the whole table was before the loop ran in
    # chunks (sampling 10 s at 1 ms costs 0.15 ms, 10 % of a robust run): simulate_s times the loop.
    # A watched run's shorter chunks up to its end read the same table (from row 0), none of their own
    head = min(CHUNK_SAMPLES, N) - 1
    first = chunk(0, head)
    # one-sample call first, on the first chunk's table (sampling a table of its own cost 0.12 ms, measured):
    # loads the cached machine code so that simulate_s times the loop alone
    run(controller.initial_state(), R[:0], new_stream(), new_carry(), 0, 0, (first[0], options_for(0, 0, 0)))
    cstate, stream, carry = controller.initial_state(), new_stream(), new_carry()
    with watch or nullcontext():
        t0 = time.perf_counter()
        k0, count, status, index = 0, 0, 0, -1
        while k0 < N and status == 0:
            k1 = min(k0 + size, N) - 1
            prepared = None
            if k0 <= head:  # in the first table: the full first chunk, or a watched run's shorter ones
                k1 = min(k1, head)
                prepared = first if k1 == head and k0 == 0 else (first[0], options_for(k0, k1, 0))
            count, status, index = run(cstate, R, stream, carry, k0, k1, prepared)
            k0 = k1 + 1
            if watch is not None and not (size := watch.after(count)):
                break
        elapsed = time.perf_counter() - t0
    kept = (count - 1) // every + 1 if opt.record else 0
    R = R[:kept]
    series = {name: R[:, sl] for name, sl in columns.items()}
    meta = {"controller": controller.name, "controller_state": cstate, "sample_dt": opt.dt, "samples": count}
    rec = build_record(plant, opt.dt * every, np.arange(kept) * (opt.dt * every), series, elapsed, meta, status,
                       index, t_last=(count - 1) * opt.dt)  # fmt: skip
    signal = None if watch is None else watch.signal
    if signal is not None:
        rec.meta["signal"] = signal  # also when it came after the last chunk: the caller was asked to stop
    if signal is not None and status == 0 and count < N:
        rec.status = "interrupted"
        rec.failure = (f"interrupted by {signal} at t = {(count - 1) * opt.dt:.6g} s of {opt.horizon:g} s: "
                       f"the results cover the {count} samples run until then")  # fmt: skip
    if stream is not None:
        acc, ring_t, ring_e, _, _ = stream
        rec.stream = {"count": count, "dt": opt.dt, **STREAM.unpack(acc, {"m": m})._asdict(),
                      "ring_t": ring_t, "ring_e": ring_e}  # fmt: skip
    return rec
