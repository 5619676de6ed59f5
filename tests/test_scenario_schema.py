import json
import subprocess
import sys

import jsonschema
import msgspec
import numpy as np
import pytest

from risefly.cli import main
from risefly.errors import InputError
from risefly.scenario import read_scenario, shipped_scenarios
from risefly.scenario_schema import ScenarioFile, validate_scenario


@pytest.fixture(scope="module")
def schema():
    # the real command, as an editor's set-up would run it
    out = subprocess.run(
        [sys.executable, "-m", "risefly.cli", "schema"], capture_output=True, text=True, timeout=120, check=True
    )
    return json.loads(out.stdout)


def test_schema_is_valid_json_schema(schema):
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"].endswith("2020-12/schema") and schema["additionalProperties"] is False
    assert set(schema["properties"]) == {f.encode_name for f in msgspec.structs.fields(ScenarioFile)}


@pytest.mark.parametrize("name", shipped_scenarios())
def test_shipped_scenarios_validate_against_the_printed_schema(schema, name):
    data, _ = read_scenario(name)
    jsonschema.Draft202012Validator(schema).validate(data)
    validate_scenario(data)


def test_editor_and_risefly_refuse_the_same_misspelling(schema):
    data, _ = read_scenario("osprey")
    data = {**data, "reference": {**data["reference"], "x_m_0": 0.0}}
    with pytest.raises(jsonschema.ValidationError, match="x_m_0"):
        jsonschema.Draft202012Validator(schema).validate(data)
    with pytest.raises(InputError, match=r"\[reference\]: unknown key 'x_m_0' \(did you mean 'x_m0'\?\)"):
        validate_scenario(data)


@pytest.mark.parametrize(
    "text, msg",
    [
        ("horizn = 5.0\n", "scenario: unknown key 'horizn' (did you mean 'horizon'?)"),
        ("[reference]\nbandwith = 2.0\n", "[reference]: unknown key 'bandwith' (did you mean 'bandwidth'?)"),
        ("[limits.thrust]\nsaturaton = 1.0\n", "[limits.thrust]: unknown key 'saturaton' (did you mean 'saturation'?)"),
        ("[gust]\nonst = 1.0\n", "[gust]: unknown key 'onst' (did you mean 'onset'?)"),
        ("[metrix]\nQ = 1.0\n", "unknown key 'metrix' (did you mean 'metrics'?)"),
        ('x0 = [1.0, "a", 0, 0, 0, 0, 0, 0]\n', "x0 entry 2 must be a number, got 'a'"),
        ("plant = 5\n", "plant must be a string or a table, got 5"),
        ('limits = "yes"\n', "limits must be true/false or a table, got 'yes'"),
        ("[reference]\nu_m = [{ amplitude = 1.0 }]\n", "reference.u_m entry 1: missing key 'type'"),
    ],
)
def test_bad_scenario_file_one_line_exit_2(tmp_path, capsys, text, msg):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1, err


def test_names_with_spaces_are_quoted_in_messages():
    with pytest.raises(InputError, match='limits."elevator left".rate must be a number'):
        validate_scenario({"limits": {"apply": True, "elevator left": {"rate": "fast"}}})


def test_inline_plant_errors_name_row_and_column():
    plant = {"A": [[-1.0, "x"], [0.0, -1.0]], "B": [[1.0], [0.0]], "C": [[1.0, 0.0]]}
    with pytest.raises(InputError, match="plant.A row 1, column 2 must be a number, got 'x'"):
        validate_scenario({"plant": plant})


def test_python_overrides_with_numpy_and_tuples_pass():
    validate_scenario({"x0": np.zeros(8), "metrics": {"Q": (1.0, 2.0)}, "horizon": np.float64(2.0)})


def test_domain_checks_stay_after_the_schema(tmp_path, capsys):
    # the schema passes a well-formed negative dt; the meaning check still names it
    path = tmp_path / "s.toml"
    path.write_text("dt = -0.001\n")
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "dt" in err and err.count("\n") == 1


def test_signal_positions_in_messages_are_1_based():
    from risefly.scenario import load_scenario

    u_m = [0.0, 0.0, [1.0, {"type": "square"}], 0.0]
    with pytest.raises(InputError, match="reference.u_m entry 3, term 2: unknown signal type 'square'"):
        load_scenario("osprey", {"reference": {"u_m": u_m}})
    with pytest.raises(InputError, match="reference.u_m entry 3, term 2 must be a number or a table, got 'x'"):
        load_scenario("osprey", {"reference": {"u_m": [0.0, 0.0, [1.0, "x"], 0.0]}})
