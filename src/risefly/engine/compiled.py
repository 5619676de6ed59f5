"""Python front end of the compiled engine: validate, pre-sample, run :func:`run_loop`, wrap the record."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from risefly.actuators import ActuatorLimits
from risefly.controllers.base import Controller
from risefly.controllers.dispatch import kind_tag
from risefly.disturbances import Disturbance
from risefly.engine.kernel import run_loop
from risefly.errors import InputError
from risefly.models.plant import Plant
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
    """

    horizon: float = 10.0
    dt: float = 1e-3
    integrator: str = "euler"
    substeps: int = 1
    limits: ActuatorLimits | None = None
    disturbance: Disturbance | None = None
    divergence_bound: float = 1e8

    def __post_init__(self) -> None:
        positive_scalar(self.horizon, "horizon")
        positive_scalar(self.dt, "dt")
        positive_scalar(self.divergence_bound, "divergence_bound")
        if self.integrator not in INTEGRATORS:
            raise InputError(f"unknown integrator {self.integrator!r}; use one of {', '.join(INTEGRATORS)}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise InputError(f"substeps must be a positive integer, got {self.substeps!r}")
        if self.dt > self.horizon:
            raise InputError(f"dt ({self.dt:g} s) is longer than the horizon ({self.horizon:g} s)")

    @property
    def n_steps(self) -> int:
        """Number of controller samples after t = 0."""
        return int(round(self.horizon / self.dt))

    def input_times(self) -> np.ndarray:
        """Times at which the integrator reads u_m (see :func:`run_loop`)."""
        per = self.substeps if self.integrator == "euler" else 2 * self.substeps
        return np.arange(self.n_steps * per + 1) * (self.dt / per)


def csr(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(indptr, indices, data) of a dense matrix, the form the kernel multiplies with."""
    rows, cols = np.nonzero(M)
    indptr = np.zeros(M.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=M.shape[0]), out=indptr[1:])
    return indptr, cols.astype(np.int64), np.ascontiguousarray(M[rows, cols], dtype=float)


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
) -> SimulationRecord:
    """Wrap sampled series (``x, x_m, y, y_m, u, u_cmd``) as a record; marks a divergence.

    ``status`` and ``index`` are the loop's codes (0 finished, 1 a state, 2 an input diverged).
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
        rec.failure = failure_message(rec, status, index)
    return rec


def failure_message(record: SimulationRecord, status: int, index: int) -> str:
    """One line saying when and where a run diverged."""
    if status == 1:
        t_fail = record.t[-1] + record.dt
        return f"diverged at t = {t_fail:.4g} s: state {record.states[index]} became non-finite or exploded"
    return f"diverged at t = {record.t[-1]:.4g} s: input {record.inputs[index]} became non-finite or exploded"


def simulate(
    plant: Plant, controller: Controller, reference: ReferenceModel, x0: object, options: SimOptions | None = None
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

    Returns
    -------
    SimulationRecord
        ``status == "diverged"`` (with ``failure`` set) if the run left the bounded region; the
        record then holds every sample up to the failure.
    """
    opt = options or SimOptions()
    x0v = check_loop(plant, controller, reference, x0)
    cp = plant.compiled()
    um_table = reference.sample_inputs(opt.input_times())
    if opt.limits is not None and opt.limits.saturation.size != plant.m:
        raise InputError(f"actuator limits have {opt.limits.saturation.size} entries, plant has {plant.m} inputs")
    dist = opt.disturbance
    if dist is not None and dist.vector.size != plant.n:
        raise InputError(f"disturbance vector has {dist.vector.size} entries, plant has {plant.n} states")
    N = opt.n_steps + 1
    n, m = plant.n, plant.m
    R = np.empty((N, 2 * n + 4 * m))  # [x, x_m, y, y_m, u, u_cmd] per row
    # gust and limits are runtime flags, the disturbance a type-level option (see engine.kernel)
    if opt.limits is None:
        limits = (False, np.full(m, np.inf), np.full(m, np.inf))
    else:
        limits = (True, opt.limits.saturation, opt.limits.rate)
    gust = (cp.gust_vector, cp.gust_params)
    dist_arg = None if dist is None else (dist.vector, np.array([dist.start, dist.stop]))
    xm_signals = np.empty(0) if controller.reads & {"x_m", "x"} else None  # type-level flag
    params = controller.params()
    args = (
        cp.A,
        cp.B,
        cp.C,
        reference.A_m,
        reference.B_m,
        (cp.nl_state, cp.nl_of, cp.nl_function, cp.nl_coefficient),
        gust,
        dist_arg,
        um_table,
        kind_tag(controller.kind),
        params,
    )
    tail = (
        xm_signals,
        controller.reads_second_derivative,
        limits,
        opt.integrator == "rk4",
        x0v,
        reference.x_m0,
        opt.dt,
        int(opt.substeps),
        opt.divergence_bound,
    )
    # one-sample call first: loads the cached machine code so that simulate_s times the loop alone
    run_loop(*args, controller.initial_state(), *tail, np.empty((1, R.shape[1])))
    cstate = controller.initial_state()
    t0 = time.perf_counter()
    count, status, index = run_loop(*args, cstate, *tail, R)
    elapsed = time.perf_counter() - t0
    R = R[:count]
    cu = 2 * n + 2 * m
    series = {
        "x": R[:, :n],
        "x_m": R[:, n : 2 * n],
        "y": R[:, 2 * n : 2 * n + m],
        "y_m": R[:, 2 * n + m : cu],
        "u": R[:, cu : cu + m],
        "u_cmd": R[:, cu + m :],
    }
    meta = {"controller": controller.name, "controller_state": cstate}
    rec = build_record(plant, opt.dt, np.arange(count) * opt.dt, series, elapsed, meta, status, index)
    if status != 0:  # name the sampled-data bound when a channel was past it (risefly check)
        from risefly.preflight import divergence_hint

        rec.failure += divergence_hint(plant, controller, opt)
    return rec
