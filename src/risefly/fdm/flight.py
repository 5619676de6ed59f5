"""Fly a risefly controller on a JSBSim aircraft: trim, linearise, get gains, close the loop.

The loop runs at the controller rate from Python: read y from JSBSim; one compiled call
(:func:`risefly.fdm.sample.flight_sample`) advances the reference model (exact ZOH discretisation),
runs the controller kernel the engine inlines, clips to the command range and applies the
robust family's anti-windup; the command is held for ``substeps`` JSBSim steps.

Gains come from no table of per-aircraft numbers:
- the robust family (robust, robust_optimal, robust_adaptive, nn_robust): K and beta from the
  self-tuning procedure (:func:`risefly.tuning.tune_gains`, tune -> freeze) run on the aircraft's
  own linearisation at this trim, with this manoeuvre and this sample time, from K = beta = 1,
  rates gamma = 100, Lambda = 2 (3.31). The tuned gains are projected onto the sampled-loop
  bound K_i <= 0.5 / (|Omega_ii| dt) (a quarter of the Euler stability limit 2 / (|Omega_ii| dt) of
  e' = -|Omega_ii| K e), beta_i <= Lambda K_max,i: without it the unbounded tuning law drives the
  pitch channel of a c172p at 100 Hz past that limit within seconds (measured). The family flies
  with tanh(5e) in place of Sgn(e), as the thesis did on its real rig (Sec. 3.5): at 100 Hz the Sgn
  term's chatter (beta dt per sample) is as large as the commanded rates (measured on the
  linearised c172p at dt = 10 ms: pitch-rate RMS error 1.26 times the reference's RMS with Sgn,
  0.044 with tanh(5e));
- pid: Kp_i = omega_c / |Omega_ii|, Ki_i = Kp_i omega_c / 2 with omega_c = 15 rad/s and
  Omega = CB of the linearisation (a loop-shaping rule on the model's own scale);
- lqr (oracle at trim): the discrete-time Riccati design on the linearisation at the flight's
  sample time, Q = diag(1 I_8, 1e4 I_4), R = I (Bryson-like for normalised commands; the
  continuous design has no solution here: [[A, B], [C, 0]] has rank 10 of 12);
- mackunis2009: B-hat = the linearisation's B.
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np

from risefly.controllers import registry
from risefly.controllers.dispatch import kind_tag
from risefly.engine.compiled import SimOptions, build_record
from risefly.errors import DivergedError, InputError
from risefly.fdm.jsbsim_plant import DEFAULT_INPUTS, DEFAULT_OUTPUTS, Disturbances, FlightCondition, JSBSimPlant
from risefly.fdm.linearize import linearize, state_properties
from risefly.jit import specialisation
from risefly.models.plant import Plant
from risefly.record import SimulationRecord
from risefly.reference import ReferenceModel, first_order_reference
from risefly.scenario import Scenario, build_controller
from risefly.zoh import zoh

#: Controllers ``risefly fly`` offers (from the registry: every controller not marked unflyable).
FLY_CONTROLLERS = registry.flyable()
_FAMILY = ("robust", "robust_optimal", "robust_adaptive", "nn_robust")

#: The default manoeuvre: pitch-rate and roll-rate doublets, an airspeed step, yaw rate held at 0.
DEFAULT_MANOEUVRE: dict[str, Any] = {
    "pitch_rate": {"type": "doublet", "amplitude": 0.05, "start": 2.0, "width": 2.0},
    "roll_rate": {"type": "doublet", "amplitude": 0.1, "start": 8.0, "width": 2.0},
    "velocity": {"type": "step", "amplitude": 2.0, "time": 13.0},
    "yaw_rate": {"type": "constant", "value": 0.0},
}
HORIZON_S = 25.0
REFERENCE_BANDWIDTH = 2.0  # rad/s, first-order reference per output
PID_CROSSOVER = 15.0  # rad/s
TUNE_RATE = 100.0  # gamma_K = gamma_beta of the tuning run
TUNE_MARGIN = 0.5  # K_max = TUNE_MARGIN / (|Omega_ii| dt)
LAMBDA = 2.0  # (3.31)
TANH_GAIN = 5.0  # tanh(5 e) in place of Sgn(e), as on the thesis' rig (Sec. 3.5)


@dataclass
class Flight:
    """A finished (or stopped) flight: the record and what produced it."""

    record: SimulationRecord
    aircraft: str
    trim: dict[str, Any]
    linear: Plant
    D: list[float]
    gains: dict[str, Any]
    observed: dict[str, np.ndarray] = field(default_factory=dict)
    controller_s: float = 0.0
    fdm_s: float = 0.0
    warnings: list[str] = field(default_factory=list)  # pre-flight check on the linearisation


def manoeuvre_specs(outputs: tuple[str, ...], overrides: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Command signal specs per output: the default manoeuvre with ``overrides`` (name -> spec)."""
    specs = dict(DEFAULT_MANOEUVRE)
    specs.update(overrides or {})
    unknown = set(overrides or {}) - set(outputs)
    if unknown:
        raise InputError(
            f"manoeuvre names unknown output(s) {', '.join(sorted(unknown))}; outputs: {', '.join(outputs)}"
        )
    return [specs.get(o, {"type": "constant", "value": 0.0}) for o in outputs]


def _linear_scenario(linear: Plant, reference: ReferenceModel, dt: float, horizon: float) -> Scenario:
    # the robust controller of the tuning run: its K, beta are the starting point; Lambda of (3.31)
    controller = build_controller(
        {"name": "robust", "K": 1.0, "beta": 1.0, "Lambda": LAMBDA, "sign_function": "tanh", "tanh_gain": TANH_GAIN},
        linear,
    )
    m = linear.m
    return Scenario(
        name=f"{linear.name}_tuning",
        description="linearised aircraft at trim",
        plant=linear,
        reference=reference,
        controller=controller,
        x0=np.zeros(linear.n),
        options=SimOptions(horizon=horizon, dt=dt),
        Q=np.eye(linear.p),
        R=np.eye(m),
        data={},
    )


def design_gains(name: str, linear: Plant, reference: ReferenceModel, dt: float, horizon: float) -> dict[str, Any]:
    """Controller spec for ``name`` on this aircraft, by the rules of the module docstring."""
    if name not in FLY_CONTROLLERS:
        raise InputError(f"unknown controller {name!r} for fly; use one of {', '.join(FLY_CONTROLLERS)}")
    if name in _FAMILY:
        from risefly.tuning import tune_gains

        sc = _linear_scenario(linear, reference, dt, horizon)
        K_max = TUNE_MARGIN / (np.abs(np.diag(linear.omega)) * dt)
        res = tune_gains(sc, 1.0, 1.0, TUNE_RATE, TUNE_RATE, K_max, LAMBDA * K_max)
        return {
            "name": name,
            "K": res.K.tolist(),
            "beta": res.beta.tolist(),
            "Lambda": LAMBDA,
            "sign_function": "tanh",
            "tanh_gain": TANH_GAIN,
        }
    if name == "pid":
        omega = linear.omega
        Kp = PID_CROSSOVER / np.abs(np.diag(omega))
        return {"name": "pid", "Kp": Kp.tolist(), "Ki": (Kp * PID_CROSSOVER / 2.0).tolist()}
    if name == "lqr":
        return {"name": "lqr", "q_x": 1.0, "q_i": 1e4, "r": 1.0, "dt": dt}
    return {"name": name}


def fly(
    aircraft: str,
    controller: str = "robust",
    condition: FlightCondition | None = None,
    control_rate_hz: float = 100.0,
    substeps: int = 10,
    horizon: float = HORIZON_S,
    manoeuvre: dict[str, Any] | None = None,
    disturbances: Disturbances | None = None,
    gains: dict[str, Any] | None = None,
    outputs: tuple[str, ...] = DEFAULT_OUTPUTS,
    inputs: tuple[str, ...] = DEFAULT_INPUTS,
    backend: str = "numba",
    warnings: TextIO | None = None,
) -> Flight:
    """Trim ``aircraft``, design ``controller`` for it and fly the manoeuvre in JSBSim.

    Parameters
    ----------
    aircraft : str
        Bundled JSBSim aircraft.
    controller : str
        One of :data:`FLY_CONTROLLERS`.
    condition : FlightCondition, optional
        Default 4000 ft, 100 kt, heading 0.
    control_rate_hz, substeps
        Controller rate and JSBSim steps per sample.
    horizon : float
        Flight length [s].
    manoeuvre : dict, optional
        Output name -> command signal spec, replacing the default's entry.
    disturbances : Disturbances, optional
    gains : dict, optional
        Controller spec to use instead of :func:`design_gains` (e.g. gains from an earlier flight).
    outputs, inputs : tuple of str
        Tracked outputs and commanded inputs (as many of each; see :class:`JSBSimPlant`).
    backend : {"numba", "c"}
        ``"c"``: each sample runs the exported C (:class:`risefly.export.binding.CFlightSample`).
    warnings : file, optional
        Where the pre-flight warnings of the linearised loop are written before the flight, one
        ``risefly: warning:`` line each (default: nowhere); they are in ``Flight.warnings`` either way.

    Returns
    -------
    Flight
        ``record.status == "diverged"`` if the FDM produced a non-finite output; the record then
        holds every sample up to it.
    """
    if not (np.isfinite(horizon) and horizon > 0):
        raise InputError(f"horizon must be a positive number of seconds, got {horizon}")
    jsb = JSBSimPlant(aircraft, condition, control_rate_hz, substeps, outputs, inputs, disturbances)
    jsb.trim()
    linear = linearize(jsb)
    if jsb.outputs == DEFAULT_OUTPUTS:
        # the thesis' decoupling assumption: longitudinal (v, alpha, q, theta) / lateral subsystems
        linear = linear.with_subsystems((((0, 1, 2, 3), (0, 1)), ((4, 5, 6, 7), (2, 3))))
    trim = jsb.trim()  # FGLinearization perturbs the model: re-trim before flying
    jsb.start_disturbances()
    reference = first_order_reference(linear, REFERENCE_BANDWIDTH, manoeuvre_specs(jsb.outputs, manoeuvre))
    dt = jsb.dt
    spec = dict(gains) if gains else design_gains(controller, linear, reference, dt, horizon)
    ctrl = build_controller(spec, linear)
    from risefly.sdu import sdu_decomposition

    D = np.asarray(sdu_decomposition(linear.omega).D, dtype=float).tolist()
    from risefly.preflight import announce_loop

    # risefly check on the linearisation, before flying; the caller says where its lines go
    found = announce_loop(linear, ctrl, dt, stream=warnings if warnings is not None else io.StringIO())
    try:
        flight = _close_loop(jsb, linear, reference, ctrl, spec, D, trim, horizon, backend)
    except FlightDivergedError as exc:
        exc.flight.warnings = found
        raise
    flight.warnings = found
    return flight


def _close_loop(jsb, linear, reference, ctrl, spec, D, trim, horizon, backend="numba") -> Flight:
    from risefly.fdm.sample import (
        REF_SIGNALS,
        Law,
        RefModel,
        SampleBuffers,
        SampleInputs,
        anti_windup_fields,
        flight_sample,
    )

    dt = jsb.dt
    n, m = linear.n, linear.m
    N = int(round(horizon / dt)) + 1
    t_grid = np.arange(N) * dt
    um = np.ascontiguousarray(reference.sample_inputs(t_grid))
    # exact ZOH step of the reference model (3.1)
    Ad, Bd = zoh(reference.A_m, reference.B_m, dt, what="the reference model")
    Am, Bm, C = reference.A_m, reference.B_m, np.ascontiguousarray(linear.C)
    limits = jsb.limits()
    xm = reference.x_m0.copy()
    tag, params, state = kind_tag(ctrl.kind), ctrl.params(), ctrl.initial_state()
    reads_ref = bool(ctrl.reads & {"x_m", "x"})
    ref = np.zeros(REF_SIGNALS * n) if reads_ref else np.empty(0)
    anti_windup = anti_windup_fields(ctrl)  # by field name: the thesis' robust family
    c_sample = None
    if backend == "c":  # the exported C: reference model, controller, limits and anti-windup
        from risefly.export.binding import CFlightSample

        c_sample = CFlightSample(ctrl, reference, linear.C, dt)
    props = state_properties()
    x_trim = np.array([jsb.fdm[p] * s for p, s in props])
    xv = np.zeros(n)
    u, u_app, ym, e = np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m)
    law = Law(params=params, state=state, limits=limits, anti_windup=anti_windup)
    model = RefModel(A=Am, B=Bm, C=C, Ad=Ad, Bd=Bd)
    out = SampleBuffers(xm=xm, ref=ref, u=u, u_app=u_app, ym=ym, e=e, nxt=np.zeros(n), saved=np.zeros(2 * m))
    y_k = np.zeros(m)  # the sample's measurement: the bound specialisation below reads arrays of fixed types

    def inputs(k: int) -> SampleInputs:
        return SampleInputs(t=k * dt, dt=dt, y=y_k, um=um[k], um_prev=um[k - 1] if k else um[0],
                            xv=xv if reads_ref else ref)  # fmt: skip

    sample: Any = specialisation(flight_sample, tag, law, model, inputs(0), out) if c_sample is None else None
    rows = {k: np.full((N, w), np.nan) for k, w in (("y", m), ("y_m", m), ("u", m), ("u_cmd", m), ("x_m", n), ("x", n))}
    observed: dict[str, list[float]] = {}
    status, failure = "ok", ""
    ctrl_s = fdm_s = 0.0
    count = 0
    for k in range(N):
        t = k * dt
        y = jsb.outputs_now()
        if not np.all(np.isfinite(y)):
            bad = jsb.outputs[int(np.argmin(np.isfinite(y)))]
            status, failure = "diverged", f"JSBSim output {bad} became non-finite at t = {t:.3f} s"
            break
        xv[:] = [jsb.fdm[p] * s for p, s in props]
        xv -= x_trim  # the state deviation: read by the LQR oracle only, recorded for all
        rows["x_m"][k] = xm
        c0 = time.perf_counter()
        if c_sample is not None:
            c_sample.sample(y, um[k], limits, xm, ym, u, u_app)
        else:
            y_k[:] = y
            sample(tag, law, model, inputs(k), out)
        ctrl_s += time.perf_counter() - c0
        rows["y"][k], rows["y_m"][k], rows["u"][k], rows["u_cmd"][k], rows["x"][k] = y, ym, u_app, u, xv
        for key, val in jsb.observe().items():
            observed.setdefault(key, []).append(val)
        count = k + 1
        if k == N - 1:
            break
        f0 = time.perf_counter()
        jsb.step(u_app)
        fdm_s += time.perf_counter() - f0
    series = {key: arr[:count] for key, arr in rows.items()}
    meta = {"controller": ctrl.name, "aircraft": jsb.aircraft}
    rec = build_record(linear, dt, t_grid[:count], series, ctrl_s + fdm_s, meta, 0, -1)
    rec.status, rec.failure = status, failure  # the FDM's own failure, not one of the engine's codes
    flight = Flight(
        rec,
        jsb.aircraft,
        trim,
        linear,
        D,
        spec,
        {k: np.asarray(v) for k, v in observed.items()},
        ctrl_s,
        fdm_s,
    )
    if status != "ok":
        raise FlightDivergedError(failure, flight)
    return flight


class FlightDivergedError(DivergedError):
    """The FDM produced a non-finite output; ``flight`` (and ``record``) hold what was flown."""

    def __init__(self, message: str, flight: Flight) -> None:
        super().__init__(message, flight.record)
        self.flight = flight
