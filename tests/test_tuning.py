import json
import tomllib

import numpy as np
import pytest

from risefly.cli import main
from risefly.controllers import CONTROLLERS
from risefly.errors import DivergedError, InputError
from risefly.scenario import load_scenario
from risefly.tuning import to_toml, tune_gains


def test_tune_from_poor_gains_beats_the_thesis_gains():
    # thesis Sec. 3.4.1: gains self-tuned, frozen, re-run; from K = beta = 1 the tuned gains must track the
    # Osprey references with RMS error no worse than the hand-given (3.30) on every output
    sc = load_scenario("osprey")
    res = tune_gains(sc, K0=1.0, beta0=1.0)
    assert np.all(res.K > 10.0) and np.all(res.beta > 10.0)  # it did move far from the poor start
    for name, rms in res.frozen.rms_error.items():
        assert rms <= res.scenario_gains.rms_error[name], name
    poor = load_scenario("osprey", {"controller": {"K": 1.0, "beta": 1.0}})
    from risefly.engine import simulate
    from risefly.metrics import compute_metrics

    m_poor = compute_metrics(simulate(poor.plant, poor.controller, poor.reference, poor.x0, poor.options))
    assert all(m_poor.rms_error[n] > 2 * res.frozen.rms_error[n] for n in ("pitch_rate", "roll_rate"))


def test_too_fast_rates_are_reported_as_divergence():
    with pytest.raises(DivergedError, match="lower --gamma"):
        tune_gains(load_scenario("osprey"), gamma_K=1e5, gamma_beta=1e5)


def test_toml_writer_round_trips_scenarios():
    for name in ("osprey", "twin_rotor", "osprey_high_disturbance"):
        data = load_scenario(name).data
        assert tomllib.loads(to_toml(data)) == data


def test_cli_tune_writes_a_runnable_scenario(tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    assert main(["tune", "twin_rotor", "--out", str(out)]) == 0
    capsys.readouterr()
    data = tomllib.loads(out.read_text())
    assert data["controller"]["name"] == "robust" and len(data["controller"]["K"]) == 2
    assert data["controller"]["K"] != [15.0, 15.0]
    assert main(["simulate", str(out), "--json"]) == 0
    assert '"status": "ok"' in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["tune", "osprey", "--gamma-K", "-1"], "gamma_K"),
        (["tune", "osprey", "--from-K", "nan"], "NaN"),
        (["simulate", "osprey", "--controller", "robust_adaptive", "--gain", "Gamma=-2"], "Gamma must be positive"),
        (["simulate", "osprey", "--controller", "robust_optimal", "--gain", "R=-1"], "R must be positive definite"),
        (["simulate", "osprey", "--controller", "nn_robust", "--gain", "k_n=0"], "k_n"),
    ],
)
def test_bad_tuning_and_family_input_exit_2(capsys, argv, msg):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_controller_runs_from_the_cli(capsys, name):
    assert main(["simulate", "twin_rotor", "--controller", name, "--json", "--horizon", "5"]) == 0
    assert '"status": "ok"' in capsys.readouterr().out


def test_toml_writer_escapes_strings():
    data = {"description": 'a "quoted" path C:\\temp\tand a tab, ünïcode', "controller": {"name": "robust"}}
    assert tomllib.loads(to_toml(data)) == data


_ODD_PLANT = """
name = "odd names"
states = ['pitch "q" rate', "roll rate"]
inputs = ["elevator 'e'", 'aileron "a" = 1']
outputs = ['pitch "q" rate', "roll rate [deg/s]"]
A = [[-1.0, 0.2], [0.1, -2.0]]
B = [[2.0, 0.1], [0.0, 1.5]]
C = [[1.0, 0.0], [0.0, 1.0]]
"""

_ODD_SCENARIO = """
name = "odd"
plant = "plant.toml"
horizon = 3.0
[x0]
'pitch "q" rate' = 0.5
"roll rate" = -0.2
[reference]
commands = [{ type = "sine", amplitude = 1.0, omega = 1.0 }, { type = "step", amplitude = 0.5 }]
[controller]
name = "robust"
K = 10.0
beta = 2.0
Lambda = 2.0
[limits]
apply = true
"elevator 'e'" = { saturation = 50.0 }
'aileron "a" = 1' = { saturation = 50.0, rate = 1000.0 }
"""


def test_cli_tune_out_with_spaces_and_quotes_in_names_reads_back(tmp_path, capsys):
    # names with spaces, quotes and '=' are table keys in the written scenario (x0, limits): they must be quoted
    (tmp_path / "plant.toml").write_text(_ODD_PLANT)
    (tmp_path / "odd.toml").write_text(_ODD_SCENARIO)
    out = tmp_path / "tuned.toml"
    assert main(["tune", str(tmp_path / "odd.toml"), "--out", str(out), "--json"]) == 0
    tuned = json.loads(capsys.readouterr().out)["tuned_gains"]
    data = tomllib.loads(out.read_text())
    assert data["x0"] == {'pitch "q" rate': 0.5, "roll rate": -0.2}
    assert set(data["limits"]) == {"apply", "elevator 'e'", 'aileron "a" = 1'}
    assert data["controller"]["K"] == tuned["K"] and data["controller"]["beta"] == tuned["beta"]
    sc = load_scenario(out)
    assert sc.plant.inputs == ("elevator 'e'", 'aileron "a" = 1') and sc.x0.tolist() == [0.5, -0.2]
    assert main(["simulate", str(out), "--json"]) == 0
    assert '"status": "ok"' in capsys.readouterr().out


def test_toml_writer_takes_numpy_values_and_refuses_none():
    data = {"x0": np.array([1.0, 2.0]), "dt": np.float64(0.001), "substeps": np.int64(2), "limits": {"apply": True}}
    assert tomllib.loads(to_toml(data)) == {"x0": [1.0, 2.0], "dt": 0.001, "substeps": 2, "limits": {"apply": True}}
    with pytest.raises(InputError, match="controller.K = None"):
        to_toml({"controller": {"K": None}})
