"""``risefly rig replay LOG``: re-run the controller on a log's measurements, bit for bit.

The log's header holds the scenario as run; the controller, the reference model and the limits
are rebuilt from it and stepped through the same compiled sample function as the loop, on the
logged measurements, in the logged order (catch-up steps of skipped ticks included). Every
command, unclipped and applied, and every y_m must equal the logged ones bit for bit. Metrics
(RMS, std, steady-state error, MSE of Tables 4.5 and 7.3) are recomputed from the ARMED ticks;
``--out`` draws the run (Figs. 3.15-3.18: errors and inputs) and a latency histogram.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from risefly.errors import InputError
from risefly.rig.log import F_CATCHUP, F_STEPPED, read_log
from risefly.rig.loop import RigLoop
from risefly.rig.protocol import NS_PER_US
from risefly.rig.registers import starts
from risefly.rig.tick import ARMED, ROW

#: bins of the latency histograms
HIST_BINS = 100


def _columns(header: dict[str, Any]) -> tuple[Any, dict[str, slice]]:
    """Where each field of the log's record (:data:`risefly.rig.tick.ROW`) starts, and lies."""
    dims = {"m": len(header["outputs"]), "mu": len(header["inputs"])}
    return starts(ROW, dims), ROW.slices(dims)


def _armed_rows(header: dict[str, Any], data: np.ndarray) -> np.ndarray:
    at, _ = _columns(header)
    flags = data[:, at.flags].astype(int)
    return (flags & F_STEPPED).astype(bool) & ~(flags & F_CATCHUP).astype(bool) & (data[:, at.state] == ARMED)


def log_record(header: dict[str, Any], data: np.ndarray) -> Any:
    """The ARMED ticks of a log as a :class:`~risefly.record.SimulationRecord` (for metrics and plots)."""
    from risefly.record import SimulationRecord

    rows = data[_armed_rows(header, data)]
    if rows.shape[0] == 0:
        raise InputError("the log has no ARMED ticks: nothing to measure")
    at, sl = _columns(header)
    y, ym, u, uc = (rows[:, sl[name]] for name in ("y", "y_m", "u", "u_cmd"))
    empty = np.zeros((rows.shape[0], 0))
    return SimulationRecord(
        t=rows[:, at.t_ctrl], x=empty, x_m=empty, y=y, y_m=ym, u=u, u_cmd=uc, dt=1.0 / header["rate"], states=(),
        inputs=tuple(header["inputs"]), outputs=tuple(header["outputs"]),
        output_units=tuple(header["output_units"]), input_units=tuple(header["input_units"]),
        meta={"controller": header["controller"]},
    )  # fmt: skip


def log_metrics(header: dict[str, Any], data: np.ndarray, scenario: Any = None) -> dict[str, Any]:
    """Metrics of the ARMED ticks (the scenario's Q, R for J when given)."""
    from risefly.metrics import compute_metrics

    rec = log_record(header, data)
    Q, R = (scenario.Q, scenario.R) if scenario is not None else (None, None)
    return compute_metrics(rec, Q, R).as_dict()


def replay(path: str | Path) -> dict[str, Any]:
    """Re-run a log; returns counts of records, controller steps and mismatches, and the metrics.

    Returns
    -------
    dict
        ``records``, ``steps``, ``mismatches`` (steps whose u_cmd, u or y_m differ in any bit),
        ``first_mismatch`` (tick or None), ``metrics``.
    """
    from risefly.rig.config import parse_rig
    from risefly.scenario import build_scenario

    header, data = read_log(path)
    scen = build_scenario(header["scenario"])
    rig = parse_rig(scen.data.get("rig"), scen.plant)
    backend = header.get("backend", "numba")  # the C run replays through the same exported C
    loop = RigLoop(scen, rig, link=None, log_path=None, backend=backend)  # type: ignore[arg-type]
    steps_total = data.shape[0]
    loop._prepare(steps_total / header["rate"])
    at, sl = _columns(header)
    steps = mismatches = 0
    first = None
    u_prev = loop.safe_plant.copy()
    for k in range(data.shape[0]):
        row = data[k]
        flags = int(row[at.flags])
        if flags & F_STEPPED:
            loop._step_controller(np.ascontiguousarray(row[sl["y"]]))
            steps += 1
            same = np.array_equal(loop.u_cmd, row[sl["u_cmd"]]) and np.array_equal(loop.ym, row[sl["y_m"]])
            same = same and (loop.k_ctrl - 1) * loop.dt == row[at.t_ctrl]
            if not flags & F_CATCHUP and row[at.state] == ARMED:  # ARMED at the end of the tick: u was sent
                u = np.clip(loop.u_sat, u_prev - loop.rate_dt, u_prev + loop.rate_dt)
                same = same and np.array_equal(u, row[sl["u"]])
            if not same:
                mismatches += 1
                first = int(row[at.tick]) if first is None else first
        u_prev = row[sl["u"]]
    out: dict[str, Any] = {"records": int(data.shape[0]), "steps": steps, "mismatches": mismatches}
    out["first_mismatch"] = first
    out["controller"] = header["controller"]
    try:
        out["metrics"] = log_metrics(header, data, scen)
    except InputError:
        out["metrics"] = {}
    return out


def plot_log(path: str | Path, out: str | Path) -> list[Path]:
    """Figures of a log: tracking error and input per channel (as Figs. 3.15-3.18), latency histogram."""
    from risefly.plotting import plot_record, pyplot

    header, data = read_log(path)
    rec = log_record(header, data)
    files = plot_record(rec, out, f"rig run ({header['controller']}, {header['rate']:g} Hz)")
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    at, _ = _columns(header)
    lat = data[data[:, at.latency_ns] > 0, at.latency_ns] / NS_PER_US
    ax[0].hist(lat, bins=HIST_BINS, log=True)
    ax[0].set_xlabel("read -> write latency [us]")
    ax[1].hist(np.abs(data[:, at.period_err_ns]) / NS_PER_US, bins=HIST_BINS, log=True)
    ax[1].set_xlabel("|wake-up - deadline| [us]")
    fig.tight_layout()
    p = Path(out) / "latency.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return [*files, p]


def main_replay(args: Any) -> int:
    """``risefly rig replay``: print whether the commands were reproduced; exit 1 if not."""
    res = replay(args.log)
    if args.out:
        res["figures"] = [str(p) for p in plot_log(args.log, args.out)]
    if args.json:
        print(json.dumps(res))
    else:
        verdict = (
            "bit for bit"
            if not res["mismatches"]
            else f"{res['mismatches']} MISMATCHES (first at tick {res['first_mismatch']})"
        )
        print(f"replayed {res['steps']} controller steps of {res['records']} records ({res['controller']}): {verdict}")
        for key in ("rms_error", "std_error", "ss_error", "mse"):
            if key in res["metrics"]:
                print(f"  {key:10s} " + "  ".join(f"{k} {v:.4g}" for k, v in res["metrics"][key].items()))
    return 1 if res["mismatches"] else 0
