"""The batched lanes generated from a law's kernel (risefly.montecarlo.lanegen) and the kernel subset.

The agreement of every shipped law's batched runs with its single runs is in test_montecarlo.py; here:
a law nobody wrote lanes for (the docs' deadzone PI, from a file outside src/) runs batched equal to its
single runs, the generated files cannot go stale, and what cannot run across lanes is refused in one line.
"""

from __future__ import annotations

import importlib
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from registry_util import registry_restored
from risefly.controllers import CONTROLLERS
from risefly.controllers.kernel_source import check_subset, kernel_source
from risefly.errors import InputError
from risefly.montecarlo import lanegen
from risefly.montecarlo.sweep import Sweep, SweepSpec, _same_structure
from test_montecarlo import assert_matches, scenario_file, single_run_metrics

EXAMPLE = Path(__file__).resolve().parent.parent / "docs" / "howto" / "examples" / "my_laws.py"


def _module(tmp_path: Path, name: str, text: str):
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(text))
    sys.path.insert(0, str(tmp_path))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(tmp_path))


@pytest.fixture(scope="module")
def user_law(tmp_path_factory):
    folder = tmp_path_factory.mktemp("laws")
    (folder / "lanes_user_laws.py").write_text(EXAMPLE.read_text())
    sys.path.insert(0, str(folder))
    try:
        with registry_restored():  # the law registers itself: later tests see the registry as before
            yield importlib.import_module("lanes_user_laws").DeadzonePI
    finally:
        sys.path.remove(str(folder))
        sys.modules.pop("lanes_user_laws", None)


@pytest.fixture(autouse=True)
def _laws_of_one_test_restored():
    with registry_restored():
        yield


def test_a_users_law_runs_batched_equal_to_its_single_runs(user_law, tmp_path):
    extra = [{"target": "bias[elevator|rudder]", "distribution": "normal", "mean": 0.0, "std": 0.01,
              "mode": "absolute"}]  # fmt: skip
    path = scenario_file(tmp_path, extra, horizon=4.0, limits={"apply": True})
    sweep = Sweep(SweepSpec(path, controller=user_law.name, draws=1000))
    values = sweep.model.values(sweep.chunk_normals(0)[:7])
    cols = sweep.evaluate(values)
    for r in range(values.shape[0]):
        rec, mt = single_run_metrics(sweep, values[r])
        assert_matches(cols, r, rec, mt)
    assert "deadzone_pi_step_lanes" in lanegen.lane_source(user_law)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_the_loaded_lanes_file_is_the_generated_source(name):
    cls = CONTROLLERS[name]
    mod = lanegen.lanes_for(cls)
    assert mod.path.read_text() == mod.source == lanegen.lane_source(cls)
    assert mod.path.name.startswith("lanes_") and mod.path.parent.name == "lanes"
    compile(mod.source, str(mod.path), "exec")  # valid Python, as numba reads it


def test_the_file_name_is_its_content_hash_so_an_edit_gives_another_file(tmp_path, user_law):
    text = EXAMPLE.read_text().replace("params[P.ki] * err", "params[P.ki] * err * 1.0")
    edited = _module(tmp_path, "lanes_edited_law", text.replace('name = "deadzone_pi"', 'name = "deadzone_pi_edited"'))
    a, b = lanegen.lanes_for(user_law), lanegen.lanes_for(edited.DeadzonePI)
    assert a.path != b.path and "err * 1.0" in b.source and "err * 1.0" not in a.source
    # a file whose content is not what its name says (an interrupted write, an edit) is written again
    a.path.write_text(a.source.replace("dt *", "2.0 * dt *"))
    lanegen._LOADED.clear()
    lanegen._BY_CLASS.clear()
    again = lanegen.lanes_for(user_law)
    assert again.path == a.path and a.path.read_text() == a.source


def test_a_structure_field_that_differs_between_runs_is_refused():
    cls = CONTROLLERS["robust"]
    ctrl = cls(D=[1, 1, 1, 1], K=15, beta=5, Lambda=2)
    rows = np.repeat(ctrl.params()[None], 3, axis=0)
    _same_structure(cls, ctrl.dims(), rows)  # equal: accepted
    rows[1, cls.param_layout.offset("mode", ctrl.dims())] = 1.0
    with pytest.raises(InputError, match="differ in 'mode'"):
        _same_structure(cls, ctrl.dims(), rows)


BAD = {
    "while": ("    while e[0] > 0.0:\n        u[0] = 0.0\n", "'while' is not in the kernel subset"),
    "comprehension": ("    u[0] = [v for v in e][0]\n", "a ListComp expression"),
    "unknown call": ("    u[0] = print(e[0])\n", "'print'"),
    "string": ("    u[0] = len('text')\n", "'len'"),
    "keyword": ("    u[0] = max(e[0], 0.0, key=None)\n", "keyword argument"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_outside_the_subset_is_refused_in_one_line_naming_the_construct_and_line(tmp_path, case):
    body, words = BAD[case]
    text = "import numpy as np\n\n\ndef step(params, state, t, dt, e, y, ym, ref, x, u):\n" + body
    mod = _module(tmp_path, f"subset_case_{case.replace(' ', '_')}", text)
    with pytest.raises(InputError) as info:
        check_subset(kernel_source(mod.step))
    msg = str(info.value)
    assert words in msg and "\n" not in msg and f"subset_case_{case.replace(' ', '_')}.py:5" in msg, msg


def test_a_loop_whose_range_differs_between_runs_cannot_run_across_lanes(tmp_path):
    text = """
        from risefly.controllers.layout import Field, Layout

        PARAMS = Layout("varying_params", [Field("count")], mutable=False)
        at = PARAMS.index_function()


        def step(params, state, t, dt, e, y, ym, ref, x, u):
            P = at(params)
            for i in range(int(params[P.count])):
                u[0] = 0.0
    """
    mod = _module(tmp_path, "varying_loop_law", text)
    gen = lanegen._Generator()
    with pytest.raises(InputError, match=r"varying_loop_law.py:10: a loop whose range differs between runs"):
        gen.function(kernel_source(mod.step), lanegen.KERNEL_KINDS)


def test_a_kernel_that_assigns_its_per_run_argument_is_refused(tmp_path):
    # in the lanes that argument is the caller's scratch row: an assignment would write the caller's value
    text = """
        from risefly.jit import kernel


        @kernel
        def bump(flag, u):
            flag = flag + 1.0
            u[0] = flag


        def step(params, state, t, dt, e, y, ym, ref, x, u):
            first = 1.0 * (e[0] > 0.0)
            bump(first, u)
            u[1] = first
    """
    mod = _module(tmp_path, "assigns_argument_law", text)
    with pytest.raises(InputError, match=r"assigns_argument_law.py:7: an assignment to the per-run argument 'flag'"):
        lanegen._Generator().function(kernel_source(mod.step), lanegen.KERNEL_KINDS)


def test_a_value_chosen_under_a_per_run_condition_is_per_run(tmp_path):
    # k is a constant in each branch, but which constant depends on the run: it must not be read from one lane
    text = """
        def step(params, state, t, dt, e, y, ym, ref, x, u):
            if e[0] > 0.0:
                k = 1.0
            else:
                k = 2.0
            for i in range(e.shape[0]):
                u[i] = k * e[i]
    """
    mod = _module(tmp_path, "controlled_value_law", text)
    gen = lanegen._Generator()
    gen.function(kernel_source(mod.step), lanegen.KERNEL_KINDS)
    code = "\n".join("\n".join(fn) for fn in gen.code)
    assert "scr[0, ll] = 1.0" in code and "u[i, ll] = scr[0, ll] * e[i, ll]" in code, code
