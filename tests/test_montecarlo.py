"""risefly montecarlo: the batched engine against the single-run engine, specs, store, statistics, replay."""

import json
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from risefly.cli import main
from risefly.controllers import CONTROLLERS
from risefly.engine import simulate
from risefly.metrics import compute_metrics
from risefly.montecarlo import store
from risefly.montecarlo.stats import cvar, failure_intervals, summarize
from risefly.montecarlo.sweep import Sweep, SweepSpec
from risefly.scenario import build_scenario, read_scenario
from risefly.tuning import write_scenario

METRIC_KEYS = ("rms_error", "ss_error", "std_error", "mse", "rms_input", "std_input")


def scenario_file(tmp_path: Path, extra: list[dict] | None = None, keep: bool = True, **top) -> str:
    """The shipped example scenario with changed top-level keys and extra (or only: keep=False) parameters."""
    data, _ = read_scenario("osprey_montecarlo")
    data.update(top)
    params = data["uncertainty"]["parameter"] if keep else []
    data["uncertainty"] = {**data["uncertainty"], "parameter": params + (extra or [])}
    path = tmp_path / "mc.toml"
    write_scenario(data, path)
    return str(path)


def single_run_metrics(sweep: Sweep, values: np.ndarray):
    sc = build_scenario(sweep.scenario_data(values))
    rec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    return rec, compute_metrics(rec, sc.Q, sc.R)


def assert_matches(cols, r, rec, mt):
    assert cols["samples"][r] == rec.t.size
    assert (cols["diverged"][r]) == (not rec.ok)
    if not rec.ok:
        return
    d = mt.as_dict()
    for key in METRIC_KEYS:
        for name, val in d[key].items():
            got = cols[f"{key}.{name}"][r]
            assert abs(got - val) <= 1e-12 * abs(val) + 1e-300, (key, name, got, val)
    for key in ("J", "mse_mean"):
        assert abs(cols[key][r] - d[key]) <= 1e-12 * abs(d[key]), key
    assert cols["max_abs_input.elevator"][r] == pytest.approx(np.max(np.abs(rec.u[:, 0])), rel=1e-12)


# Each controller under a different option set (every option is a runtime flag of one compiled kernel).
OPTIONS = {
    "robust": {"integrator": "rk4", "substeps": 2, "limits": {"apply": True}},
    "robust_optimal": {"integrator": "euler", "substeps": 2},
    "robust_adaptive": {"integrator": "rk4"},
    "nn_robust": {"limits": {"apply": True}},
    "mackunis2009": {},
    "pid": {"integrator": "rk4", "substeps": 1},
    "lqr": {"substeps": 3},
    "robust_selftuning": {"limits": {"apply": True}},
}


@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
def test_batched_equals_single_run(tmp_path, controller):
    extra = [
        {"target": "bias[elevator|rudder]", "distribution": "normal", "mean": 0.0, "std": 0.01, "mode": "absolute"},
        {"target": "effectiveness[aileron]", "distribution": "uniform", "lo": 0.7, "hi": 1.0, "mode": "replace"},
    ]
    if controller == "robust":
        extra.append({"target": "gain.K", "distribution": "uniform", "lo": -0.2, "hi": 0.2, "mode": "relative"})
    # sensor noise on two outputs (the controller reads y + v, the metrics the true y). Below the level
    # that drives the rate-limited actuators into saturation: there (about 5e-3 rad/s here) a run is
    # sensitive to its last bit (x0 (1 + 1e-15) moved one RMS error by 5 %, measured), and engines
    # that sum in different orders agree in distribution only
    extra.append({"target": "noise[roll_rate|yaw_rate]", "distribution": "uniform", "lo": 1e-4, "hi": 1e-3,
                  "mode": "replace"})  # fmt: skip
    path = scenario_file(tmp_path, extra, horizon=6.0, **OPTIONS[controller])
    sweep = Sweep(SweepSpec(path, controller=controller, draws=1000))
    values = sweep.model.values(sweep.chunk_normals(0)[:11])  # a partial group: spare lanes repeat the last run
    noise = [j for j, name in enumerate(sweep.model.names) if name.startswith("noise[")]
    values[np.ix_([0, 9, 10], noise)] = 0.0  # noise-free runs in a noisy group (the last one fills the spares)
    cols = sweep.evaluate(values, threads=2)
    for r in range(values.shape[0]):
        rec, mt = single_run_metrics(sweep, values[r])
        assert_matches(cols, r, rec, mt)
    assert "noise" in sweep.scenario_data(values[1]) and "noise" not in sweep.scenario_data(values[0])


def test_batched_robust_tanh_equals_single_run(tmp_path):
    # the robust law runs across lanes; its tanh(k e) branch (Sec. 3.5) is a separate loop
    data, _ = read_scenario("osprey_montecarlo")
    controller = {**data["controller"], "sign_function": "tanh", "tanh_gain": 50.0}
    path = scenario_file(tmp_path, horizon=6.0, controller=controller)
    sweep = Sweep(SweepSpec(path, draws=1000))
    values = sweep.model.values(sweep.chunk_normals(0)[:9])
    cols = sweep.evaluate(values)
    for r in range(9):
        rec, mt = single_run_metrics(sweep, values[r])
        assert_matches(cols, r, rec, mt)


def test_divergence_matches_single_run(tmp_path):
    # a huge B error flips the sign of CB on some draws: those runs diverge in both engines alike
    extra = [{"target": "B[roll_rate,aileron]", "distribution": "uniform", "lo": -2.5, "hi": 0.5, "mode": "relative"}]
    extra.append({"target": "A", "distribution": "uniform", "lo": -0.3, "hi": 0.3})
    path = scenario_file(tmp_path, extra, keep=False, horizon=5.0, divergence_bound=1e3)
    sweep = Sweep(SweepSpec(path, draws=1000))
    values = sweep.model.values(sweep.chunk_normals(0)[:16])
    cols = sweep.evaluate(values)
    assert cols["diverged"].any() and not cols["diverged"].all()
    for r in range(16):
        rec, mt = single_run_metrics(sweep, values[r])
        assert_matches(cols, r, rec, mt)
        assert cols["passed"][r] == (not cols["diverged"][r] and cols["worst_relative_rms_error"][r] <= 0.1)


def test_std_with_a_large_thrust_bias_equals_single_run(tmp_path):
    # an actuator bias of about 1 kN on the thrust, held by the robust law (u near -1 kN after the first
    # tens of ms) over 60 s: |mean u| is 30-50 times std u. E[u^2] - E[u]^2 cancels there (the batched
    # std of these runs was 3e-11 to 2e-10 off with it); the batched std must agree as every other metric does
    extra = [{"target": "bias[thrust]", "distribution": "uniform", "lo": 950.0, "hi": 1050.0, "mode": "absolute"}]
    path = scenario_file(tmp_path, extra, horizon=60.0)
    sweep = Sweep(SweepSpec(path, draws=1000))
    values = sweep.model.values(sweep.chunk_normals(0)[:8])
    cols = sweep.evaluate(values)
    for r in range(values.shape[0]):
        rec, mt = single_run_metrics(sweep, values[r])
        assert rec.ok and abs(np.mean(rec.u[:, 1])) > 25.0 * np.std(rec.u[:, 1])
        assert_matches(cols, r, rec, mt)
        sc = build_scenario(sweep.scenario_data(values[r]))
        streamed = compute_metrics(simulate(sc.plant, sc.controller, sc.reference, sc.x0,
                                            replace(sc.options, record=False)), sc.Q, sc.R)  # fmt: skip
        for key in ("std_error", "std_input"):
            for name, val in getattr(streamed, key).items():
                got = cols[f"{key}.{name}"][r]
                assert abs(got - val) <= 1e-12 * abs(val) + 1e-300, (key, name, got, val)


def test_chunks_do_not_depend_on_threads_and_seed_by_chunk_index(tmp_path):
    path = scenario_file(tmp_path, horizon=1.0)
    sweep = Sweep(SweepSpec(path, draws=2500, chunk_size=1000))
    assert sweep.n_chunks == 3 and sweep.chunk_rows(2) == (2000, 500)
    a = sweep.chunk_table(1, threads=1)
    b = sweep.chunk_table(1, threads=2)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    spawned = np.random.SeedSequence(sweep.model.seed).spawn(3)[1]
    expect = np.random.default_rng(spawned).standard_normal((1000, len(sweep.model.variables)))
    np.testing.assert_array_equal(sweep.chunk_normals(1), expect)


def test_cli_sweep_resumes_and_replays_worst_run(tmp_path, capsys):
    path = scenario_file(tmp_path, horizon=2.0)
    out = tmp_path / "out"
    argv = ["montecarlo", path, "--draws", "2100", "--chunk-size", "1000", "--out", str(out), "--json", "--no-progress"]
    assert main(argv) == 0
    first = json.loads(capsys.readouterr().out)
    rob = first["controllers"]["robust"]
    assert rob["chunks_computed"] == 3 and rob["failure"]["runs"] == 2100
    # a damaged chunk is recomputed, whole ones are read back
    store.chunk_path(out / "robust", 1).write_bytes(b"not parquet")
    assert main(argv) == 0
    again = json.loads(capsys.readouterr().out)["controllers"]["robust"]
    assert again["chunks_computed"] == 1 and again["chunks_resumed"] == 2
    assert again["failure"] == rob["failure"] and again["cvar"] == rob["cvar"]
    frame = store.read_results(out / "robust")
    assert frame["run"].tolist() == list(range(2100))
    assert (out / "report.html").read_text().count("<img") == 1
    # the worst run replays in `risefly simulate` bit for bit
    worst = Path(rob["worst_runs"][0])
    run = int(worst.stem.split("run")[-1])
    res = subprocess.run(
        [sys.executable, "-m", "risefly.cli", "simulate", str(worst), "--json", "--out", str(out / "replay")],
        capture_output=True,
        text=True,
    )  # with --out the metrics come from the record, as single_run_metrics' do (streamed: equal to ~1e-15)
    assert res.returncode in (0, 1), res.stderr
    replay = json.loads(res.stdout)["metrics"]
    row = frame[frame["run"] == run].iloc[0]
    for key in METRIC_KEYS:
        for name, val in replay[key].items():
            assert abs(row[f"{key}.{name}"] - val) <= 1e-12 * abs(val) + 1e-300
    sweep = Sweep(SweepSpec(path, draws=2100, chunk_size=1000))
    values = np.array([row[v] for v in sweep.model.names])
    rec, mt = single_run_metrics(sweep, values)
    assert json.loads(json.dumps(mt.as_dict())) == replay  # the file reconstructs every bit of the draw
    written = np.array(tomllib.loads(worst.read_text())["true_plant"]["A"])
    np.testing.assert_array_equal(written, sweep.perturbed(values[None])["A"][0])
    assert rec.status == row["status"]


def test_resume_refuses_another_sweep(tmp_path, capsys):
    path = scenario_file(tmp_path, horizon=0.5)
    out = tmp_path / "o"
    assert main(["montecarlo", path, "--draws", "1000", "--out", str(out), "--json", "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["montecarlo", path, "--draws", "1000", "--seed", "7", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "another sweep" in err


@pytest.mark.parametrize(
    ("extra", "flags", "needle"),
    [
        ([{"target": "A[pitch_rate,banana]"}], [], "unknown state 'banana'"),
        ([{"target": "wing_area"}], [], "unknown parameter 'wing_area'"),
        ([{"target": "A", "distribution": "uniform", "lo": 0.3, "hi": -0.3}], [], "lo = 0.3 > hi = -0.3"),
        ([{"target": "gain.K", "distribution": "lognormal", "lo": 1, "hi": 2}], [], "unknown distribution"),
        ([{"target": "noise"}], [], "nominal std 0"),
        ([], ["--draws", "-5"], "draws must be a positive integer"),
        ([], ["--scheduler", "tcp://127.0.0.1:9"], "cannot reach the Dask scheduler"),
    ],
)
def test_bad_specs_one_line_exit_2(tmp_path, capsys, extra, flags, needle):
    path = scenario_file(tmp_path, extra, horizon=0.5)
    code = main(["montecarlo", path, "--out", str(tmp_path / "o"), "--no-progress", *flags])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and needle in err, err


@pytest.mark.parametrize(
    ("address", "problem"),
    [
        ("tcp://127.0.0.1:99999", "port 99999 is out of range"),
        ("tls://127.0.0.1:0", "port 0 is out of range"),
        ("tcp://127.0.0.1", "no port"),  # was a ValueError traceback from distributed, exit 1
        ("tcp://127.0.0.1:abc", "port 'abc' is not a whole number"),
        ("tcp://:8786", "no host"),
        ("tcp://nosuch.invalid:8786", "host 'nosuch.invalid' does not resolve"),
    ],
)
def test_bad_scheduler_address_one_line_exit_2(tmp_path, address, problem):
    out = tmp_path / "o"
    argv = ["montecarlo", "osprey_montecarlo", "--draws", "1000", "--out", str(out), "--scheduler", address]
    res = subprocess.run([sys.executable, "-m", "risefly.cli", *argv], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr, res.stderr
    assert problem in res.stderr and "PORT 1-65535" in res.stderr and f"--scheduler {address!r}" in res.stderr
    assert not out.exists()  # refused before any work


def test_unknown_requirement_metric(tmp_path, capsys):
    data, _ = read_scenario("osprey_montecarlo")
    data["requirement"] = {"rms_error.banana": 0.1}
    path = tmp_path / "r.toml"
    write_scenario(data, path)
    assert main(["montecarlo", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "unknown metric 'rms_error.banana'" in capsys.readouterr().err


def test_statistics():
    f = failure_intervals(0, 2996)
    assert f["upper_bound_one_sided"] == pytest.approx(1e-3, rel=0.01)  # the "3/n" rule
    f = failure_intervals(10, 1000)
    lo, hi = f["clopper_pearson"]
    wlo, whi = f["wilson"]
    assert lo < 0.01 < hi and wlo < 0.01 < whi and lo < wlo  # the exact interval is the wider
    v = np.arange(1, 101, dtype=float)
    assert cvar(v, 0.05) == pytest.approx(98.0) and cvar(v, 0.01) == 100.0
    assert cvar(np.append(v, np.inf), 0.05) == np.inf
    import pandas as pd

    rng = np.random.default_rng(0)
    a = rng.uniform(size=4000)
    b = rng.uniform(size=4000)
    err = a**3 + 0.01 * b
    frame = pd.DataFrame(
        {"a": a, "b": b, "worst_relative_rms_error": err, "passed": err < 0.9, "status": ["ok"] * 4000}
    )
    s = summarize(frame, ["b", "a"])
    assert list(s["sensitivity"]) == ["a", "b"] and s["sensitivity"]["a"]["error"] > 0.95
    assert s["failure"]["failures"] == int(np.sum(err >= 0.9))


def test_sin_polynomial_within_two_ulp():
    from numba import njit

    from risefly.montecarlo.batched import _sin_poly

    @njit
    def apply(x, shift):
        out = np.empty_like(x)
        for i in range(x.size):
            out[i] = _sin_poly(x[i], shift)
        return out

    x = np.concatenate([np.linspace(-10.0, 10.0, 200001), np.random.default_rng(0).uniform(-1e4, 1e4, 100000)])
    for shift, ref in ((0, np.sin(x)), (1, np.cos(x))):
        err = np.abs(apply(x, shift) - ref)
        assert np.all(err <= 2.0 * np.spacing(np.abs(ref)) + 1e-300)


def test_a_batch_whose_runs_differ_in_the_gust_shape_is_refused(monkeypatch):
    """The batched gust reads H, V0 and the airspeed's state from the first run: the others must match."""
    sweep = Sweep(SweepSpec("osprey_montecarlo", draws=8))
    values = sweep.model.values(sweep.chunk_normals(0))
    real = sweep.perturbed

    def other_h(v):
        out = real(v)
        out["gust"][3, 2] *= 2.0  # H of run 3
        return out

    monkeypatch.setattr(sweep, "perturbed", other_h)
    with pytest.raises(ValueError, match="differ in the gust's shape"):
        sweep.evaluate(values, threads=1)


def test_nominal_noise_with_a_drawn_zero_replays_without_noise(tmp_path):
    extra = [{"target": "noise[roll_rate|yaw_rate]", "distribution": "uniform", "lo": 0.0, "hi": 1.0, "mode": "scale"}]
    path = scenario_file(tmp_path, extra, horizon=2.0, noise={"std": {"roll_rate": 5e-4, "yaw_rate": 2e-4}, "seed": 2})
    sweep = Sweep(SweepSpec(path, controller="robust", draws=1000))
    values = sweep.model.values(sweep.chunk_normals(0)[:3])
    noise = [sweep.model.names.index(f"noise[{o}]") for o in ("roll_rate", "yaw_rate")]
    values[0, noise] = 0.0  # this run's sensors are exact: its replay must not get the nominal noise
    cols = sweep.evaluate(values)
    assert sweep.scenario_data(values[0])["noise"]["std"] == [0.0, 0.0, 0.0, 0.0]
    written = sweep.scenario_data(values[1])["noise"]
    assert written["seed"] == int(sweep.perturbed(values)["noise_seed"][1]) and written["std"][2] > 0.0
    for r in range(3):
        rec, mt = single_run_metrics(sweep, values[r])
        assert_matches(cols, r, rec, mt)


def test_montecarlo_prints_the_preflight_warnings_first_and_in_json(tmp_path, capsys):
    # dt = 5 ms puts the robust law's roll channel past the sampled-data bound (issue's first case)
    path = scenario_file(tmp_path, horizon=0.2, dt=0.005)
    out = tmp_path / "o"
    assert main(["montecarlo", path, "--draws", "200", "--out", str(out), "--json", "--no-progress"]) == 0
    cap = capsys.readouterr()
    payload = json.loads(cap.out)
    assert any(w.startswith("roll_rate") and "sampled-data" in w for w in payload["warnings"]), payload["warnings"]
    assert "risefly: warning: roll_rate" in cap.err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["warnings"] == payload["warnings"]
    # the nominal scenario is clean at its own dt: no warning
    path = scenario_file(tmp_path, horizon=0.2)
    assert main(["montecarlo", path, "--draws", "200", "--out", str(tmp_path / "p"), "--json", "--no-progress"]) == 0
    assert json.loads(capsys.readouterr().out)["warnings"] == []
