"""The kernel-to-C translator: a law of one's own exports, and what leaves the kernel subset is refused in one line."""

from __future__ import annotations

import importlib
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from registry_util import registry_restored
from risefly.errors import InputError
from risefly.export.binding import CController, compiler
from risefly.export.generator import generate
from risefly.export.verify import Replay, kernel_commands, relative_difference

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler on this machine")
STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2"]

#: A law outside risefly using the subset's constructs: a helper returning a real, loops over module
#: tuples (one of pairs), min/max, a conditional expression, views, a division, a running sum declared
#: ``integral`` (compensated in float) and one updated through a local.
LAW = '''
"""A test law."""
import math

import numpy as np

from risefly.controllers.base import Controller
from risefly.controllers.layout import Field, Layout
from risefly.jit import kernel

COEFS = (0.5, 0.25, 0.125)
PAIRS = ((1.0, 2.0), (3.0, 0.5))
PARAMS = Layout("NAME_params", [Field("D", "m"), Field("kp"), Field("ki"), Field("lim", "m"), Field("tau")],
                mutable=False)
STATE = Layout("NAME_state", [Field("started"), Field("I", "m", "int err", integral=True),
                              Field("J", "m", "int |err|", integral=True), Field("prev", "m")], mutable=True)
params_at, state_at = PARAMS.index_function(), STATE.index_function()


@kernel
def shape(v, on):
    acc = 0.0
    for c in COEFS:
        acc = acc * v + c
    for a, b in PAIRS:
        acc = acc + a * math.tanh(b * v) if on else acc - a
    return min(max(acc, -2.0), 2.0)


@kernel
def NAME_step(params, state, t, dt, e, y, ym, ref, x, u):
    m = e.shape[0]
    P, S = params_at(params, m), state_at(state, m)
    lim = params[P.lim : P.lim + m]
    I = state[S.I : S.I + m]
    if state[S.started] == 0.0:
        for i in range(m):
            I[i] = 0.0
            state[S.J + i] = 0.0
            state[S.prev + i] = e[i]
        state[S.started] = 1.0
    a = dt / (params[P.tau] + dt)
    for i in range(m):
        err = -e[i]
        rate = (state[S.prev + i] - e[i]) / dt
        core = params[P.kp] * err + I[i] + a * shape(rate, err > 0.0 or i == 0)
        u[i] = params[P.D + i] * min(max(core, -lim[i]), lim[i])
        I[i] += dt * params[P.ki] * err
        j = state[S.J + i]
        j = j + dt * abs(err)
        state[S.J + i] = j
        state[S.prev + i] = e[i]


class NAME_law(Controller):
    """A test law."""

    name = "NAME"
    kernel = NAME_step
    param_layout, state_layout = PARAMS, STATE

    def __init__(self, m=3):
        super().__init__(m)

    def dims(self):
        return {"m": self.m}

    def param_values(self):
        return {"D": [1.0, -1.0, 1.0][: self.m], "kp": 2.0, "ki": 3.0, "lim": np.full(self.m, 0.7), "tau": 0.02}
'''


@pytest.fixture(autouse=True)
def _registry_restored():
    """The test laws register themselves; later tests in this process see the registry as before."""
    with registry_restored():
        yield


def _law(tmp_path, monkeypatch, name, source=LAW):
    folder = tmp_path / name
    folder.mkdir()
    (folder / f"{name}.py").write_text(textwrap.dedent(source).replace("NAME", name))
    monkeypatch.syspath_prepend(str(folder))
    return importlib.import_module(name)


def _replay(m, n=4000, seed=3):
    rng = np.random.default_rng(seed)
    y = np.cumsum(rng.normal(0.0, 0.01, (n, m)), axis=0)
    ym = 0.2 * np.sin(np.arange(n)[:, None] * 1e-2 + np.arange(m)[None, :])
    return Replay(y, ym, np.zeros((n, 0)), 1e-3)


def test_a_law_of_ones_own_exports_and_equals_its_kernel(tmp_path, monkeypatch):
    mod = _law(tmp_path, monkeypatch, "tlaw_a")
    ctrl = mod.tlaw_a_law(3)
    rep = _replay(3)
    u_kernel, state = kernel_commands(ctrl, rep)
    for precision in ("double", "float"):
        ex = generate(ctrl, rep.dt, precision)
        ex.write(tmp_path / precision)
        extra = ["-Wdouble-promotion"] if precision == "float" else []
        proc = subprocess.run(["cc", *STRICT, *extra, "-c", f"{ex.base}.c"], cwd=tmp_path / precision,
                              capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        assert "static real shape(real v, int on)" in ex.source
        assert ("rf_kadd(&state->I[i]" in ex.source) == (precision == "float")
        assert ("rf_kadd(&state->J[i]" in ex.source) == (precision == "float")
        cc = CController(ctrl, rep.dt, precision)
        cc.reset(rep.dt)
        u_c = cc.run(rep.y, rep.y_m, None)
        diff = relative_difference(u_c, u_kernel)
        if precision == "double":
            assert diff <= 1e-12, diff
            np.testing.assert_allclose(cc.state, state, rtol=1e-12, atol=1e-12)
        else:
            assert diff <= 1e-4, diff
    assert "6 tanh calls (2 M)" in generate(ctrl, rep.dt).header  # 2 per call of shape, one call per output


@pytest.mark.parametrize(
    "old, new, message",
    [
        (
            "    for i in range(m):\n        err = -e[i]",
            "    i = 0\n    while i < m:\n        err = -e[i]\n        i += 1",
            "'while' is not in the kernel subset",
        ),
        (
            "        err = -e[i]\n",
            "        err = -e[i]\n        double = err\n",
            "identifier 'double' cannot be a C name",
        ),
        (
            "        err = -e[i]\n",
            "        err = -e[i]\n        \u03c0 = err\n",
            "identifier '\\u03c0' cannot be a C name",
        ),
        ("        err = -e[i]\n", "        err = -e[i]\n        tmp = np.zeros(m)\n", "the call np.zeros(...)"),
        ("        err = -e[i]\n", "        err = -e[i]\n        print(err)\n", "a call of 'print'"),
        ("        err = -e[i]\n", "        err = t * e[i]\n", "reading 't'"),
        ("        err = -e[i]\n", "        err = -e[-1]\n", "a negative index"),
        ("        err = -e[i]\n", "        err = -ref[i]\n", "reading 'ref' (the law's reads do not name x_m"),
        ("        err = -e[i]\n", "        err = -e[i] // 2.0\n", "'//' of run-time values"),
    ],
)
def test_outside_the_subset_is_one_line_naming_the_line(tmp_path, monkeypatch, old, new, message):
    name = f"tlaw_bad{abs(hash(new)) % 10**8}"
    source = textwrap.dedent(LAW).replace(old, new, 1)
    assert source != textwrap.dedent(LAW)
    mod = _law(tmp_path, monkeypatch, name, source)
    with pytest.raises(InputError) as info:
        generate(getattr(mod, f"{name}_law")(3), 1e-3)
    text = str(info.value)
    assert "\n" not in text and message in text, text
    line = next(i for i, ln in enumerate(source.splitlines(), 1) if new.strip().splitlines()[-1].strip() in ln)
    if "while" in message:
        line = next(i for i, ln in enumerate(source.splitlines(), 1) if ln.strip().startswith("while"))
    assert text.startswith(f"kernel {name}.py:{line}: "), text


def test_a_field_that_is_not_a_c_name_and_a_hostile_doc(tmp_path, monkeypatch):
    name = "tlaw_fields"
    bad = textwrap.dedent(LAW).replace('Field("tau")', 'Field("tau", doc="x */ int injected; /* \\u00e9")')
    mod = _law(tmp_path, monkeypatch, name, bad)
    ex = generate(getattr(mod, f"{name}_law")(3), 1e-3)
    assert "int injected" not in ex.header.replace("* / int injected", "")
    (tmp_path / "h.h").write_text(ex.header)
    (tmp_path / "t.c").write_text('#include "h.h"\nint main(void) { return 0; }\n')
    out = subprocess.run(["cc", *STRICT, "-fsyntax-only", str(tmp_path / "t.c")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    name2 = "tlaw_cfield"
    mod2 = _law(tmp_path, monkeypatch, name2, textwrap.dedent(LAW).replace('Field("tau")', 'Field("int")')
                .replace("params[P.tau]", "params[P.int]").replace('"tau": 0.02', '"int": 0.02'))  # fmt: skip
    with pytest.raises(InputError, match="identifier 'int' cannot be a C name"):
        generate(getattr(mod2, f"{name2}_law")(3), 1e-3)


def test_the_shipped_kernels_compensate_exactly_the_declared_integrals():
    """Float builds: rf_kadd on int_e, Pi (robust), Iu, Iy, Is (MacKunis), G, Xi (learning); PID's I not."""
    from risefly.scenario import load_scenario

    want = {
        "robust": {"int_e", "Pi"},
        "nn_robust": {"int_e", "Pi", "G", "Xi"},
        "mackunis2009": {"Iu", "Iy", "Is", "G", "Xi"},
        "pid": set(),
    }
    for name, fields in want.items():
        sc = load_scenario("osprey", {"controller": {"name": name}})
        src = generate(sc.controller, 1e-3, "float").source
        import re

        got = set(re.findall(r"rf_kadd\(&state->(\w+)\[", src))
        assert got == fields, (name, got)
        assert "rf_kadd" not in generate(sc.controller, 1e-3, "double").source


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
