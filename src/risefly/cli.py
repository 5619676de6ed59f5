"""The ``risefly`` command line.

``risefly simulate [SCENARIO] [flags]`` runs one closed-loop simulation and prints its metrics;
``risefly tune [SCENARIO]`` self-tunes the robust gains, freezes them and re-runs;
``risefly reproduce`` runs every study of the thesis and writes the side-by-side report;
``risefly linearize`` / ``risefly fly`` trim, linearise and fly a JSBSim aircraft.
Exit codes: 0 success, 2 bad input (one line on stderr), 1 failure at run time (e.g. divergence).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from risefly.errors import InputError, RiseflyError


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and exit code 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"risefly: error: {message} (see risefly {self.prog.split()[-1]} --help)\n")
        raise SystemExit(2)


def _floats(text: str, what: str) -> list[float] | float:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{what} must be a number or comma-separated numbers, got {text!r}") from None
    if not vals:
        raise InputError(f"{what} is empty")
    if any(math.isnan(v) or math.isinf(v) for v in vals):
        raise InputError(f"{what} contains NaN or Inf, got {text!r}")
    return vals[0] if len(vals) == 1 else vals


def _signals_payload(rec: Any) -> dict[str, Any]:
    """The record's status, signal names and units, as ``simulate --json`` and ``fly --json`` give them."""
    return {
        "status": rec.status,
        "outputs": list(rec.outputs),
        "inputs": list(rec.inputs),
        "units": {
            "outputs": dict(zip(rec.outputs, rec.output_units, strict=True)),
            "inputs": dict(zip(rec.inputs, rec.input_units, strict=True)),
        },
    }


_OVERRIDE_FLAGS = (
    "plant",
    "x0",
    "horizon",
    "dt",
    "integrator",
    "substeps",
    "controller",
    "sign",
    "gain",
    "limits",
    "no_gust",
)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    # a subcommand defines only the flags it offers; absent ones count as not given
    args = argparse.Namespace(**{k: getattr(args, k, None) for k in _OVERRIDE_FLAGS} | vars(args))
    ov: dict[str, Any] = {}
    if args.plant:
        ov["plant"] = args.plant
    if args.x0 is not None:
        x0 = _floats(args.x0, "--x0")
        ov["x0"] = x0 if isinstance(x0, list) else [x0]
    for key in ("horizon", "dt"):
        val = getattr(args, key)
        if val is not None:
            ov[key] = val
    if args.integrator:
        ov["integrator"] = args.integrator
    if args.substeps is not None:
        ov["substeps"] = args.substeps
    ctrl: dict[str, Any] = {}
    if args.controller:
        ctrl["name"] = args.controller
    if args.sign:
        ctrl["sign_function"] = args.sign
    for item in args.gain or []:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise InputError(f"--gain expects NAME=VALUE[,VALUE...], got {item!r}")
        ctrl[name.strip()] = _floats(value, f"gain {name.strip()}")
    if ctrl:
        ov["controller"] = ctrl
    if args.limits:
        ov["limits"] = {"apply": True}
    if args.no_gust:
        ov["gust"] = {"enabled": False}
    return ov


def _table(payload: dict[str, Any]) -> str:
    m = payload["metrics"]
    units = payload["units"]
    lines = [
        f"{payload['scenario']}: {payload['controller']} on {payload['plant']}  "
        f"({payload['horizon']:g} s, dt = {payload['dt']:g} s, {payload['integrator']}, "
        f"limits {'on' if payload['limits'] else 'off'})  status: {payload['status']}"
    ]
    head = f"{'output':<14}{'unit':<8}{'RMS error':>12}{'SS error':>12}{'error std':>12}{'RMS ref':>12}"
    lines += ["", head, "-" * len(head)]
    for name in payload["outputs"]:
        lines.append(
            f"{name:<14}{units['outputs'][name]:<8}{m['rms_error'][name]:>12.4g}"
            f"{m['ss_error'][name]:>12.4g}{m['std_error'][name]:>12.4g}{m['rms_reference'][name]:>12.4g}"
        )
    head = f"{'input':<14}{'unit':<8}{'RMS input':>12}{'input std':>12}"
    lines += ["", head, "-" * len(head)]
    for name in payload["inputs"]:
        lines.append(f"{name:<14}{units['inputs'][name]:<8}{m['rms_input'][name]:>12.4g}{m['std_input'][name]:>12.4g}")
    lines += [
        "",
        f"J (4.7) = {m['J']:.5g}    MSE (all outputs) = {m['mse_mean']:.4g}    "
        f"simulation wall time = {payload['timing']['simulate_s'] * 1e3:.3f} ms",
    ]
    if payload.get("failure"):
        lines.append(f"FAILED: {payload['failure']}")
    return "\n".join(lines)


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run ``risefly simulate``."""
    t_start = time.perf_counter()
    from risefly.engine import simulate
    from risefly.metrics import compute_metrics
    from risefly.scenario import load_scenario

    sc = load_scenario(args.scenario, _overrides(args))
    if args.out:
        out = _writable(args.out)
    rec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    metrics = compute_metrics(rec, sc.Q, sc.R) if rec.t.size else None
    payload: dict[str, Any] = {
        "scenario": sc.name,
        "plant": sc.plant.name,
        "controller": sc.controller.name,
        **_signals_payload(rec),
        "gains": sc.controller.gains(),
        "horizon": sc.options.horizon,
        "dt": sc.options.dt,
        "integrator": sc.options.integrator,
        "limits": sc.options.limits is not None,
        "metrics": metrics.as_dict() if metrics else {},
        "timing": {"simulate_s": rec.simulate_s},
    }
    if rec.failure:
        payload["failure"] = rec.failure
    if args.out:
        from risefly.plotting import plot_record

        rec.save(out)
        plot_record(rec, out / "figures", f"{sc.name} ({sc.controller.name})")
        (out / "metrics.json").write_text(json.dumps(payload, indent=2) + "\n")
    payload["timing"]["total_s"] = time.perf_counter() - t_start
    if args.json:
        print(json.dumps(payload))
    else:
        print(_table(payload))
        if args.out:
            print(f"wrote {out}/timeseries.{{npz,csv,mat}}, metrics.json, figures/*.png")
    if not rec.ok:
        sys.stderr.write(
            f"risefly: {rec.failure}" + (f" (record up to then written to {out})" if args.out else "") + "\n"
        )
        return 1
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """Run ``risefly tune``: self-tune K and beta, freeze, re-run, write the tuned scenario."""
    from risefly.scenario import load_scenario
    from risefly.tuning import tune_gains, write_scenario

    ov = _overrides(args)
    sc = load_scenario(args.scenario, ov)
    K0 = _floats(args.from_K, "--from-K")
    beta0 = _floats(args.from_beta, "--from-beta")
    res = tune_gains(sc, K0, beta0, args.gamma_K, args.gamma_beta)
    payload: dict[str, Any] = {
        "scenario": sc.name,
        "plant": sc.plant.name,
        "status": "ok",
        "outputs": list(sc.plant.outputs),
        "initial_gains": res.initial,
        "tuned_gains": {"K": res.K.tolist(), "beta": res.beta.tolist()},
        "rates": {"gamma_K": args.gamma_K, "gamma_beta": args.gamma_beta},
        "final_K_growth_pct_per_s": res.final_growth_per_s,
        "rms_error_tuned": res.frozen.rms_error,
        "rms_error_scenario_gains": res.scenario_gains.rms_error,
    }
    if args.out:
        data = dict(sc.data)
        ctrl = dict(data.get("controller", {}))
        ctrl.update({"name": "robust", "K": res.K.tolist(), "beta": res.beta.tolist()})
        data["controller"] = ctrl
        data["description"] = (
            f"{sc.description} Gains K, beta from `risefly tune` (from K = {args.from_K}, "
            f"beta = {args.from_beta}, gamma_K = {args.gamma_K:g}, gamma_beta = {args.gamma_beta:g})."
        )
        payload["written"] = str(write_scenario(data, args.out))
    if args.json:
        print(json.dumps(payload))
        return 0
    head = (
        f"{'output':<14}{'K tuned':>10}{'beta tuned':>12}{'RMS e tuned':>14}{'RMS e scenario':>16}{'K growth %/s':>14}"
    )
    lines = [
        f"{sc.name}: tuned from K = {args.from_K}, beta = {args.from_beta} "
        f"(gamma_K = {args.gamma_K:g}, gamma_beta = {args.gamma_beta:g}), frozen and re-run",
        "",
        head,
        "-" * len(head),
    ]
    for i, name in enumerate(sc.plant.outputs):
        lines.append(
            f"{name:<14}{res.K[i]:>10.4g}{res.beta[i]:>12.4g}{res.frozen.rms_error[name]:>14.4g}"
            f"{res.scenario_gains.rms_error[name]:>16.4g}{res.final_growth_per_s[name]:>14.3g}"
        )
    if args.out:
        lines += ["", f"wrote {payload['written']}  (run it: risefly simulate {payload['written']})"]
    print("\n".join(lines))
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Run ``risefly reproduce``: every study of Chapters 3-7 (or ``--only``), report in ``--out``."""
    from risefly.report import reproduce
    from risefly.studies import load_catalog

    if args.list:
        catalog = load_catalog()
        for s in catalog.studies:
            print(f"{s.id:<30} chapter {s.chapter:<7} {s.kind:<15} {s.title}")
        return 0
    outcome = reproduce(args.out, args.only, args.quick, progress=not args.no_progress)
    c = outcome.summary["counts"]
    if args.json:
        print(json.dumps({"report": str(outcome.path), "complete": outcome.complete, "counts": c}))
    else:
        slow = c["slowest_study"]
        lines = [
            "",
            f"{c['within_10pct']} of {c['reproduced_cells']} reproduced table cells within 10 % of the thesis "
            f"({c['beyond_10pct']} beyond, each with its reason); {c['hardware_cells']} hardware cells shown "
            "beside simulated experiments",
            f"{c['simulations']} simulations, {c['figures']} figures; slowest study: "
            + (f"{slow['id']} ({slow['seconds']:.1f} s)" if slow else "-"),
            f"total {outcome.summary['total_s']:.1f} s; report: {outcome.path / 'index.html'}",
        ]
        if c["failed_studies"]:
            lines.append(f"FAILED studies (see the report): {', '.join(c['failed_studies'])}")
        print("\n".join(lines))
    if not outcome.complete:
        sys.stderr.write(f"risefly: interrupted: the partial report is in {outcome.path} (marked incomplete)\n")
        return 130
    return 1 if c["failed_studies"] else 0


def _condition(args: argparse.Namespace):
    from risefly.fdm import FlightCondition

    return FlightCondition(args.altitude, args.airspeed, args.heading)


def _writable(path: str) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".risefly-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise InputError(f"cannot write to --out {out}: {exc.strerror}") from None
    return out


def cmd_linearize(args: argparse.Namespace) -> int:
    """Run ``risefly linearize``: trim a JSBSim aircraft, print A, B, C and D, optionally write a plant TOML."""
    import numpy as np

    from risefly.fdm import JSBSimPlant, linearize
    from risefly.sdu import sdu_decomposition

    jsb = JSBSimPlant(args.aircraft, _condition(args), outputs=_names(args.outputs), inputs=_names(args.inputs))
    trim = jsb.trim()
    plant = linearize(jsb)
    D = np.asarray(sdu_decomposition(plant.omega).D, dtype=float)
    payload = {
        "aircraft": args.aircraft,
        "trim": trim,
        "states": list(plant.states),
        "inputs": list(plant.inputs),
        "outputs": list(plant.outputs),
        "state_units": list(plant.state_units),
        "A": plant.A.tolist(),
        "B": plant.B.tolist(),
        "C": plant.C.tolist(),
        "CB": plant.omega.tolist(),
        "D": D.tolist(),
    }
    if args.out:
        from risefly.tuning import write_scenario

        data = {k: payload[k] for k in ("states", "inputs", "outputs", "state_units", "A", "B", "C")}
        data = {"name": f"{args.aircraft}_linear", **data, "input_units": list(plant.input_units)}
        data["output_units"] = list(plant.output_units)
        payload["written"] = str(write_scenario(data, args.out))
    if args.json:
        print(json.dumps(payload))
        return 0
    np.set_printoptions(precision=4, suppress=True, linewidth=140)
    lines = [
        f"{args.aircraft} trimmed at {trim['altitude_ft']:g} ft, {trim['airspeed_kt']:g} kt "
        f"(alpha {trim['alpha_deg']:.2f} deg; commands "
        + ", ".join(f"{k} {v:+.3f}" for k, v in trim["commands"].items())
        + f"; pitch trim {trim['pitch_trim_cmd_norm']:+.3f})",
        f"states  {', '.join(f'{s} [{u}]' for s, u in zip(plant.states, plant.state_units, strict=True))}",
        f"inputs  {', '.join(plant.inputs)} (normalised commands about trim)",
        f"outputs {', '.join(plant.outputs)}",
        f"A =\n{plant.A}",
        f"B =\n{plant.B}",
        f"C =\n{plant.C}",
        f"CB =\n{plant.omega}",
        f"D = diag({', '.join(f'{d:+g}' for d in D)})  (signs of the leading principal minors of CB)",
    ]
    if args.out:
        lines.append(f"wrote {payload['written']}  (use it: risefly simulate --plant {payload['written']})")
    print("\n".join(lines))
    return 0


def cmd_fly(args: argparse.Namespace) -> int:
    """Run ``risefly fly``: the controller on a trimmed JSBSim aircraft, the default manoeuvre."""
    from risefly.errors import DivergedError
    from risefly.fdm import Disturbances, fly
    from risefly.metrics import compute_metrics

    out = _writable(args.out) if args.out else None
    wind = _floats(args.wind, "--wind") if args.wind else [0.0, 0.0, 0.0]
    if not isinstance(wind, list) or len(wind) != 3:
        raise InputError("--wind takes north,east,down in kt, e.g. --wind 10,0,0")
    dist = Disturbances(tuple(wind), args.gust, args.gust_start, args.turbulence)
    try:
        flight = fly(
            args.aircraft,
            args.controller,
            _condition(args),
            args.rate,
            args.substeps,
            args.horizon,
            None,
            dist,
            outputs=_names(args.outputs),
            inputs=_names(args.inputs),
        )
        failure = ""
    except DivergedError as exc:
        flight = getattr(exc, "flight", None)
        if flight is None:
            raise
        failure = str(exc)
    rec = flight.record
    metrics = compute_metrics(rec) if rec.t.size else None
    payload: dict[str, Any] = {
        "aircraft": flight.aircraft,
        "trim": flight.trim,
        "controller": rec.meta["controller"],
        **_signals_payload(rec),
        "D": flight.D,
        "gains": flight.gains,
        "horizon": args.horizon,
        "dt": rec.dt,
        "substeps": args.substeps,
        "integrator": f"JSBSim x{args.substeps}",
        "limits": True,
        "disturbances": {"wind_kt": wind, "gust_fps": args.gust, "turbulence": args.turbulence},
        "metrics": metrics.as_dict() if metrics else {},
        "timing": {"simulate_s": rec.simulate_s, "controller_s": flight.controller_s, "fdm_s": flight.fdm_s},
    }
    if failure:
        payload["failure"] = failure
    if out:
        from risefly.fdm.figures import plot_flight
        from risefly.plotting import plot_record

        rec.save(out)
        plot_record(rec, out / "figures", f"{flight.aircraft} ({rec.meta['controller']})")
        plot_flight(flight, out / "figures")
        (out / "metrics.json").write_text(json.dumps(payload, indent=2) + "\n")
    if args.json:
        print(json.dumps(payload))
    else:
        print(_table({**payload, "scenario": f"{flight.aircraft} in JSBSim", "plant": flight.aircraft}))
        if out:
            print(f"wrote {out}/timeseries.{{npz,csv,mat}}, metrics.json, figures/*.png")
    if failure:
        sys.stderr.write(f"risefly: {failure}" + (f" (record up to then written to {out})" if out else "") + "\n")
        return 1
    return 0


def _names(text: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(",") if n.strip())


def _add_condition(p: argparse.ArgumentParser) -> None:
    p.add_argument("--aircraft", required=True, help="a JSBSim aircraft bundled with the jsbsim package (c172p, ...)")
    p.add_argument("--altitude", type=float, default=4000.0, help="trim altitude [ft] (default 4000)")
    p.add_argument("--airspeed", type=float, default=100.0, help="trim true airspeed [kt] (default 100)")
    p.add_argument("--heading", type=float, default=0.0, help="heading [deg]")
    p.add_argument(
        "--outputs",
        default="pitch_rate,velocity,roll_rate,yaw_rate",
        help="tracked outputs, comma-separated (also angle_of_attack, sideslip, pitch_angle, bank_angle)",
    )
    p.add_argument("--inputs", default="elevator,throttle,aileron,rudder", help="commanded inputs, as many as outputs")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``risefly`` command."""
    parser = _Parser(prog="risefly", description="Robust output-only flight control for uncertain aircraft.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sim = sub.add_parser("simulate", help="run one closed-loop simulation and print its metrics")
    sim.add_argument(
        "scenario",
        nargs="?",
        default=None,
        help="shipped scenario name (osprey, twin_rotor, osprey_high_disturbance) or a TOML file",
    )
    sim.add_argument("--plant", help="built-in plant (osprey, twin_rotor) or a plant TOML file")
    sim.add_argument(
        "--controller",
        help="robust, robust_optimal, robust_adaptive, nn_robust, mackunis2009, pid, lqr, robust_selftuning",
    )
    sim.add_argument("--x0", help="initial state, comma-separated, one value per state")
    sim.add_argument("--horizon", type=float, help="final time [s]")
    sim.add_argument("--dt", type=float, help="controller sample time [s]")
    sim.add_argument("--integrator", choices=["euler", "rk4"], help="plant integration method")
    sim.add_argument("--substeps", type=int, help="integration steps per sample")
    sim.add_argument(
        "--gain",
        action="append",
        metavar="NAME=V[,V...]",
        help="gain override, e.g. --gain K=100 --gain beta=20,20,20,20 (repeatable)",
    )
    sim.add_argument("--sign", choices=["sgn", "tanh"], help="Sgn(e) or tanh(k e) in the RISE term")
    sim.add_argument("--limits", action="store_true", help="apply the actuator limits (Table 3.1 / 3.4)")
    sim.add_argument("--no-gust", action="store_true", help="remove the 1-cos gust of (2.9)")
    sim.add_argument("--out", help="directory for time series (.npz, .csv, .mat), metrics.json and figures")
    sim.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of the table")
    sim.set_defaults(func=cmd_simulate)
    tune = sub.add_parser("tune", help="self-tune K and beta of the robust controller, freeze, re-run")
    tune.add_argument("scenario", nargs="?", default=None, help="shipped scenario name or a TOML file")
    tune.add_argument("--plant", help="built-in plant or plant TOML file")
    tune.add_argument("--x0", help="initial state, comma-separated")
    tune.add_argument("--horizon", type=float, help="tuning run length [s]")
    tune.add_argument("--dt", type=float, help="sample time [s]")
    tune.add_argument("--from-K", default="1", help="initial K of the tuning run (value or comma list)")
    tune.add_argument("--from-beta", default="1", help="initial beta of the tuning run")
    tune.add_argument("--gamma-K", type=float, default=100.0, help="adaptation rate of K")
    tune.add_argument("--gamma-beta", type=float, default=100.0, help="adaptation rate of beta")
    tune.add_argument("--out", help="write the scenario with the tuned gains to this TOML file")
    tune.add_argument("--json", action="store_true", help="print one JSON object")
    tune.set_defaults(func=cmd_tune)
    rep = sub.add_parser("reproduce", help="run every study of the thesis; write a report beside its numbers")
    rep.add_argument("--out", default="risefly-report", help="report directory (default: risefly-report)")
    rep.add_argument("--only", help="comma-separated chapters (3..7, beyond) or study ids (see --list)")
    rep.add_argument("--quick", action="store_true", help="smoke test: 20 robustness draws, low-resolution figures")
    rep.add_argument("--list", action="store_true", help="list the studies and exit")
    rep.add_argument("--no-progress", action="store_true", help="no progress bars on stderr")
    rep.add_argument("--json", action="store_true", help="print one JSON object (report path, counts)")
    rep.set_defaults(func=cmd_reproduce)
    lin = sub.add_parser("linearize", help="trim a JSBSim aircraft and print its linear model A, B, C and D")
    _add_condition(lin)
    lin.add_argument("--out", help="write the linear model as a plant TOML file")
    lin.add_argument("--json", action="store_true", help="print one JSON object")
    lin.set_defaults(func=cmd_linearize)
    fl = sub.add_parser("fly", help="fly a controller on a JSBSim aircraft (trim, gains, default manoeuvre)")
    _add_condition(fl)
    fl.add_argument(
        "--controller", default="robust", help="robust, robust_optimal, robust_adaptive, nn_robust, pid, lqr, ..."
    )
    fl.add_argument("--rate", type=float, default=100.0, help="controller rate [Hz] (default 100)")
    fl.add_argument("--substeps", type=int, default=10, help="JSBSim steps per control sample (default 10)")
    fl.add_argument("--horizon", type=float, default=25.0, help="flight length [s] (default 25)")
    fl.add_argument("--wind", help="steady wind north,east,down [kt]")
    fl.add_argument("--gust", type=float, default=0.0, help="JSBSim cosine gust magnitude [ft/s] (vertical)")
    fl.add_argument("--gust-start", type=float, default=5.0, help="gust start [s]")
    fl.add_argument(
        "--turbulence", default="none", choices=["none", "light", "moderate", "severe"], help="Milspec turbulence"
    )
    fl.add_argument("--out", help="directory for time series, metrics.json and figures")
    fl.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    fl.set_defaults(func=cmd_fly)
    from risefly.rig.cli import add_parser as add_rig_parser

    add_rig_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``risefly`` console script; returns the exit code."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # usage errors (one line, code 2) and --help (code 0)
        return int(exc.code or 0)
    try:
        return int(args.func(args))
    except RiseflyError as exc:
        sys.stderr.write(f"risefly: error: {exc}\n")
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write("risefly: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
