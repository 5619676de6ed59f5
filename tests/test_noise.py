"""Sensor noise (risefly.noise): the generator, its definition in both single-run engines, the scenario table."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import risefly.engine.compiled as compiled
from risefly.cli import main
from risefly.engine import simulate
from risefly.engine.python_loop import simulate_python
from risefly.errors import InputError
from risefly.metrics import compute_metrics
from risefly.noise import SensorNoise, noise_sample, sensor_noise, splitmix64
from risefly.scenario import load_scenario


def test_splitmix64_matches_the_reference_generator():
    # the first outputs of Vigna's splitmix64.c seeded with 0, and a pure-Python model for another seed
    assert int(splitmix64(0, 1)) == 0xE220A8397B1DCDAF
    assert int(splitmix64(0, 2)) == 0x6E789E6AA1B965F4
    mask = (1 << 64) - 1
    state = 12345
    for n in range(1, 6):
        state = (state + 0x9E3779B97F4A7C15) & mask
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        assert int(splitmix64(12345, n)) == z ^ (z >> 31)


def test_noise_is_white_gaussian_with_the_given_std():
    noise = SensorNoise([0.5, 2.0, 0.0], seed=9)
    v = sensor_noise(noise, 200_000)
    assert np.allclose(v[:, :2].mean(axis=0), 0.0, atol=0.02)
    assert np.allclose(v[:, :2].std(axis=0), [0.5, 2.0], rtol=0.01)
    assert (v[:, 2] == 0.0).all()
    z = v[:, 0] / 0.5
    assert abs(np.mean(z**4) - 3.0) < 0.05  # Gaussian kurtosis
    assert abs(np.corrcoef(v[:-1, 0], v[1:, 0])[0, 1]) < 0.01  # white
    assert abs(np.corrcoef(v[:, 0], v[:, 1])[0, 1]) < 0.01  # independent outputs
    other = sensor_noise(SensorNoise([0.5, 2.0, 0.0], seed=10), 1000)
    assert not np.allclose(other, v[:1000])


def test_noise_is_a_function_of_the_sample_index():
    noise = SensorNoise([1.0, 3.0], seed=4)
    whole = sensor_noise(noise, 500)
    assert np.array_equal(sensor_noise(noise, 200, first=300), whole[300:])
    assert noise_sample(4, 321, 1, 2, 3.0) == pytest.approx(whole[321, 1], rel=1e-15)  # compiled elsewhere


def _rig_run(**changes):
    sc = load_scenario("twin_rotor_rig")
    return sc, dataclasses.replace(sc.options, horizon=2.0, **changes)


def test_compiled_engine_adds_noise_for_the_controller_only():
    sc, opt = _rig_run(noise=SensorNoise([0.05, 0.02], seed=7))
    noisy = simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt)
    clean = simulate(sc.plant, sc.controller, sc.reference, sc.x0, dataclasses.replace(opt, noise=None))
    zero = simulate(sc.plant, sc.controller, sc.reference, sc.x0, dataclasses.replace(opt, noise=SensorNoise([0, 0])))
    assert np.array_equal(zero.u, clean.u)  # all std 0 is off, bit for bit
    assert np.max(np.abs(noisy.u - clean.u)) > 0.1  # the controller saw it
    np.testing.assert_array_equal(noisy.y, noisy.x @ sc.plant.C.T)  # the record keeps the true output
    # the per-step Python baseline, given the same definition, agrees
    ref = simulate_python(sc.plant, sc.controller, sc.reference, sc.x0, opt)
    assert np.max(np.abs(noisy.u - ref.u)) < 1e-9
    assert compute_metrics(noisy).mse_mean == pytest.approx(compute_metrics(ref).mse_mean, rel=1e-9)


def test_noise_does_not_depend_on_how_the_run_is_chunked(monkeypatch):
    sc, opt = _rig_run(noise=SensorNoise([0.05, 0.02], seed=7))
    whole = simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt)
    monkeypatch.setattr(compiled, "CHUNK_SAMPLES", 97)  # 1001 samples in 11 calls of the loop
    chunked = simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt)
    np.testing.assert_array_equal(chunked.u, whole.u)


def test_scenario_noise_table(tmp_path, capsys):
    sc = load_scenario("twin_rotor_rig", {"noise": {"std": {"yaw_rate": 0.01}, "seed": 3}})
    assert sc.options.noise.std.tolist() == [0.0, 0.01] and sc.options.noise.seed == 3
    assert load_scenario("twin_rotor_rig", {"noise": {"std": 0.02}}).options.noise.std.tolist() == [0.02, 0.02]
    for bad, needle in [
        ({"std": {"banana": 0.1}}, "unknown output 'banana'"),
        ({"std": [0.1]}, "noise.std has 1 entries, the plant has 2 outputs"),
        ({"std": -0.1}, "finite and >= 0"),
        ({"std": 0.1, "seed": -1}, "noise seed must be an integer"),
    ]:
        with pytest.raises(InputError, match=needle.replace("(", r"\(").replace(")", r"\)")):
            load_scenario("twin_rotor_rig", {"noise": bad})
    code = main(["simulate", "twin_rotor_rig", "--noise", "-1", "--json"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "noise std must be finite and >= 0" in err, err
    assert main(["simulate", "twin_rotor_rig", "--horizon", "1", "--noise", "0.01,0", "--noise-seed", "5",
                 "--json"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    clean = load_scenario("twin_rotor_rig", {"horizon": 1.0})
    rec = simulate(clean.plant, clean.controller, clean.reference, clean.x0, clean.options)
    assert out["metrics"]["rms_error"]["pitch_rate"] != compute_metrics(rec).as_dict()["rms_error"]["pitch_rate"]
