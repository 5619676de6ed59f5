"""Long horizons: chunked loop, decimated or no record, metrics streamed in the loop."""

from dataclasses import replace

import numpy as np
import pytest

import risefly.engine.compiled as engine_compiled
from risefly.engine import simulate
from risefly.errors import InputError
from risefly.metrics import compute_metrics
from risefly.scenario import load_scenario


def _flat(metrics):
    out = {}
    for key, val in metrics.as_dict().items():
        out.update({(key, k): v for k, v in val.items()} if isinstance(val, dict) else {(key,): val})
    return out


@pytest.mark.parametrize("name", ["robust", "robust_adaptive", "pid"])
def test_streamed_metrics_equal_the_record_metrics(name):
    sc = load_scenario("osprey", {"horizon": 6.0, "controller": {"name": name}})
    full = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    none = simulate(sc.plant, sc.controller, sc.reference, sc.x0, replace(sc.options, record=False))
    assert none.y.shape == (0, 4) and none.meta["samples"] == full.t.size
    a, b = _flat(compute_metrics(full, Q=2.0, R=0.5)), _flat(compute_metrics(none, Q=2.0, R=0.5))
    for key, val in a.items():
        assert b[key] == pytest.approx(val, rel=1e-12, abs=1e-300), key


def test_decimated_record_holds_every_kth_sample_and_all_sample_metrics():
    sc = load_scenario("twin_rotor", {"horizon": 3.0})
    full = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    dec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, replace(sc.options, record_every=7))
    assert np.array_equal(dec.y, full.y[::7]) and np.array_equal(dec.t, full.t[::7])
    assert dec.dt == pytest.approx(7 * full.dt)
    a, b = _flat(compute_metrics(full)), _flat(compute_metrics(dec))
    assert all(b[k] == pytest.approx(v, rel=1e-12) for k, v in a.items())


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_a_run_in_chunks_is_bit_identical(monkeypatch, integrator):
    sc = load_scenario("osprey", {"horizon": 0.5, "controller": {"name": "nn_robust"}})
    opt = replace(sc.options, integrator=integrator, substeps=2)
    whole = simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt)
    monkeypatch.setattr(engine_compiled, "CHUNK_SAMPLES", 7)
    chunked = simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt)
    for key in ("x", "x_m", "u", "u_cmd"):
        assert np.array_equal(getattr(whole, key), getattr(chunked, key)), key
    assert np.array_equal(whole.meta["controller_state"], chunked.meta["controller_state"])


def test_divergence_without_a_record_still_says_when_and_where():
    sc = load_scenario("osprey", {"dt": 0.005})
    rec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, replace(sc.options, record=False))
    full = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    assert rec.status == full.status == "diverged" and rec.failure == full.failure


def test_a_record_that_cannot_fit_is_refused_before_the_run():
    sc = load_scenario("osprey", {"horizon": 1e9})
    with pytest.raises(InputError, match="record-every"):
        simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    with pytest.raises(InputError, match="record_every must be a positive integer"):
        replace(sc.options, record_every=0)


def test_cli_streams_without_out_and_decimates_with_record_every(tmp_path, capsys):
    import json

    from risefly.cli import main

    assert main(["simulate", "twin_rotor", "--horizon", "2", "--json"]) == 0
    streamed = json.loads(capsys.readouterr().out)
    assert streamed["D"] == [1.0, 1.0]
    assert (
        main(["simulate", "twin_rotor", "--horizon", "2", "--json", "--out", str(tmp_path), "--record-every", "5"]) == 0
    )
    recorded = json.loads(capsys.readouterr().out)
    assert np.load(tmp_path / "timeseries.npz")["y"].shape == (401, 2)  # 2001 samples, every 5th
    for name, val in recorded["metrics"]["rms_error"].items():
        assert streamed["metrics"]["rms_error"][name] == pytest.approx(val, rel=1e-12)
    assert main(["simulate", "osprey", "--horizon", "1e9", "--out", str(tmp_path / "big")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "record-every" in err


def test_scenario_file_that_is_not_utf8_is_one_line(tmp_path, capsys):
    from risefly.cli import main

    bad = tmp_path / "latin1.toml"
    bad.write_bytes('horizon = 1.0\nname = "caf\xe9"\n'.encode("latin-1"))
    assert main(["simulate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not valid UTF-8" in err


def test_record_every_below_one_is_one_line(capsys):
    from risefly.cli import main

    assert main(["simulate", "twin_rotor", "--horizon", "1", "--record-every", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--record-every must be a positive integer" in err and "Traceback" not in err
