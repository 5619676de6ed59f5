"""risefly export: the generated C99 compiles cleanly, and steps like the numba kernels on Table 7.2."""

from __future__ import annotations

import ctypes
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from risefly.cli import main
from risefly.engine import simulate
from risefly.errors import InputError
from risefly.export.binding import CController, compiler
from risefly.export.exporter import export_scenario
from risefly.export.generator import generate
from risefly.export.layout import LAYOUTS
from risefly.export.target import arm_compiler, cortex_m4_size
from risefly.export.verify import kernel_commands, relative_difference, replay_of
from risefly.metrics import average_metrics, compute_metrics
from risefly.scenario import load_scenario
from risefly.thesis import table_7_2_entries, table_7_2_initial_states

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler on this machine")

CONTROLLERS = list(LAYOUTS)
STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2"]
HARNESS = Path(__file__).resolve().parents[1] / "examples" / "c_harness" / "main.c"
#: Documented bound on C (ISO C99, no fast-math) vs numba kernel (LLVM fast-math), double precision,
#: max over a run of |u_C - u_kernel| per channel relative to the channel's largest |u|.
DOUBLE_BOUND = 1e-12


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Every controller of the osprey scenario, exported in both precisions."""
    root = tmp_path_factory.mktemp("export")
    out = {}
    for precision in ("double", "float"):
        res = export_scenario("osprey", ["all"], root / precision, precision, verify=False)
        out[precision] = res
    return out


@pytest.fixture(scope="module")
def table72():
    """Per controller: scenario, the five engine runs of Table 7.2, their replays and kernel commands."""
    data = {}
    for name in CONTROLLERS:
        sc = load_scenario("osprey", {"controller": {"name": name}})
        runs = []
        for x0 in table_7_2_initial_states(sc.plant.n):
            rec = simulate(sc.plant, sc.controller, sc.reference, x0, sc.options)
            rep = replay_of(rec, sc.reference, sc.options)
            u, state = kernel_commands(sc.controller, rep)
            runs.append((x0, rec, rep, u, state))
        data[name] = (sc, runs)
    return data


def _cc(args: list[str], cwd: Path) -> None:
    proc = subprocess.run(["cc", *args], cwd=cwd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("precision", ["double", "float"])
def test_every_file_compiles_strictly_and_includes_only_math_h(exported, precision):
    res = exported[precision]
    sources = [f for f in res.files if f.suffix == ".c"]
    assert len(sources) == len(CONTROLLERS) + 1  # + the reference model
    extra = ["-Wdouble-promotion"] if precision == "float" else []
    for src in sources:
        _cc([*STRICT, *extra, "-c", src.name, "-o", src.stem + ".o"], src.parent)
    for f in res.files:
        if f.suffix in (".c", ".h"):
            text = f.read_text()
            system = set(re.findall(r"#include <([^>]+)>", text))
            assert system <= {"math.h"}, (f.name, system)
            assert "malloc" not in text and "printf" not in text


def test_no_mutable_globals(exported):
    """No writable object with static storage in any exported file (only code and read-only literals)."""
    for f in exported["double"].files:
        if f.suffix == ".c":
            obj = f.with_suffix(".o")
            if not obj.exists():
                _cc([*STRICT, "-c", f.name, "-o", obj.name], f.parent)
            syms = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
            kinds = {line.split()[-2] for line in syms.splitlines() if len(line.split()) == 3}
            assert kinds <= {"T", "t", "r"}, (f.name, kinds)  # no data, bss or common symbols


@pytest.mark.parametrize("name", CONTROLLERS)
def test_double_commands_match_the_kernel_on_table_7_2(table72, name):
    sc, runs = table72[name]
    ctrl = CController(sc.controller, sc.options.dt, "double")
    reads_ref = bool(sc.controller.reads & {"x_m"})
    worst = 0.0
    for _x0, rec, rep, u_kernel, state in runs:
        assert rec.ok and rep.y.shape[0] == 10001
        ctrl.reset(sc.options.dt)
        u_c = ctrl.run(rep.y, rep.y_m, rep.ref if reads_ref else None)
        worst = max(worst, relative_difference(u_c, u_kernel))
        # the C state struct is the kernel's state vector, element for element
        np.testing.assert_allclose(ctrl.state, state, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(state).max()))
    assert worst <= DOUBLE_BOUND, f"{name}: {worst:.3e}"


@pytest.mark.parametrize("name", CONTROLLERS)
def test_float_keeps_table_7_2_metrics_within_one_percent(table72, name):
    sc, runs = table72[name]
    ref = average_metrics([compute_metrics(r[1]) for r in runs])
    c_double = CController(sc.controller, sc.options.dt, "double")
    c_float = CController(sc.controller, sc.options.dt, "float")
    dbl = average_metrics(
        [compute_metrics(c_double.closed_loop(sc.plant, sc.reference, r[0], sc.options)) for r in runs]
    )
    flt = average_metrics(
        [compute_metrics(c_float.closed_loop(sc.plant, sc.reference, r[0], sc.options)) for r in runs]
    )
    for (key, _, row, _, a), (_, _, _, _, d), (_, _, _, _, f) in zip(
        table_7_2_entries(ref), table_7_2_entries(dbl), table_7_2_entries(flt), strict=True
    ):
        # the C closed loop is the engine's loop: in double the metrics agree to rounding
        assert abs(d - a) <= 1e-9 * abs(a), (key, row, a, d)
        dev = abs(f - a) / abs(a)
        if name == "robust_adaptive" and key == "ss" and row in ("pitch", "roll"):
            # documented exception (README): this cell moves with any 1e-7 perturbation
            assert dev <= 2.0, (key, row, a, f)
        else:
            assert dev <= 0.01, (key, row, a, f, dev)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_sanitized_harness_run(exported, table72, name, tmp_path):
    """examples/c_harness under ASan+UBSan, one Table 7.2 run: CSV in, u out, equal to the kernel."""
    res = exported["double"]
    sc, runs = table72[name]
    _x0, _rec, rep, u_kernel, _ = runs[2]
    reads_ref = bool(sc.controller.reads & {"x_m"})
    data = np.hstack([rep.y, rep.y_m, rep.ref] if reads_ref else [rep.y, rep.y_m])
    inputs = tmp_path / "in.csv"
    np.savetxt(inputs, data, delimiter=",", header="y,y_m,ref", comments="", fmt="%.17g")
    exe = tmp_path / "harness"
    flags = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O1", "-g"]
    flags += ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-DRF_GENERIC"]
    _cc([*flags, f'-DRF_HEADER="risefly_{name}.h"', f"-I{res.directory}", str(HARNESS),
         str(res.directory / f"risefly_{name}.c"), "-lm", "-o", str(exe)], tmp_path)  # fmt: skip
    with inputs.open() as fh:
        proc = subprocess.run([str(exe)], stdin=fh, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr[-2000:]
    u = np.loadtxt(proc.stdout.splitlines(), delimiter=",")
    assert u.shape == u_kernel.shape
    assert relative_difference(u, u_kernel) <= DOUBLE_BOUND


def test_harness_rejects_a_malformed_line(exported, tmp_path):
    res = exported["double"]
    exe = tmp_path / "harness"
    _cc([*STRICT, "-DRF_GENERIC", '-DRF_HEADER="risefly_robust.h"', f"-I{res.directory}", str(HARNESS),
         str(res.directory / "risefly_robust.c"), "-lm", "-o", str(exe)], tmp_path)  # fmt: skip
    proc = subprocess.run([str(exe)], input="y\n" + ",".join(["0.1"] * 8) + "\n1,2,x\n", capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "harness: line 3: expected 8 comma-separated numbers"
    assert len(proc.stdout.splitlines()) == 1


def test_init_refuses_bad_parameters(exported, tmp_path):
    res = exported["double"]
    prog = tmp_path / "bad.c"
    prog.write_text(
        '#include "risefly_robust.h"\n#include "risefly_pid.h"\n#include <stdio.h>\n'
        "int main(void) {\n"
        "  rf_robust_params p = RF_ROBUST_PARAMS_INIT; rf_robust_state s;\n"
        "  rf_pid_params q = RF_PID_PARAMS_INIT; rf_pid_state t;\n"
        '  printf("%d ", rf_robust_init(&p, &s));\n'
        '  p.dt = 0.0; printf("%d ", rf_robust_init(&p, &s)); p.dt = 0.001;\n'
        '  p.D[2] = 0.5; printf("%d ", rf_robust_init(&p, &s)); p.D[2] = 1.0;\n'
        '  p.beta[0] = -1.0; printf("%d ", rf_robust_init(&p, &s));\n'
        '  printf("%d ", rf_pid_init(&q, &t));\n'
        '  q.Kp[1] = 0.0; printf("%d\\n", rf_pid_init(&q, &t));\n'
        "  return 0;\n}\n"
    )
    _cc([*STRICT, f"-I{res.directory}", str(prog), str(res.directory / "risefly_robust.c"),
         str(res.directory / "risefly_pid.c"), "-lm", "-o", "bad"], tmp_path)  # fmt: skip
    out = subprocess.run([str(tmp_path / "bad")], capture_output=True, text=True, check=True).stdout.split()
    # robust fields: mode, tanh_gain, D, K, Lambda, beta, dt -> D is 3, beta 6, dt 7; pid: Kp is 3
    assert out == ["0", "-7", "-3", "-6", "0", "-3"]


def test_reference_model_and_limits_match_flight_sample(exported, table72, tmp_path):
    """refmodel step + robust step + limit (anti-windup) in C == risefly.fdm.sample.flight_sample."""
    from scipy.linalg import expm

    from risefly.controllers.dispatch import kind_tag
    from risefly.fdm.sample import Law, RefModel, SampleBuffers, SampleInputs, anti_windup_fields, flight_sample

    res = exported["double"]
    sc, runs = table72["robust"]
    rec = runs[1][1]
    glue = tmp_path / "glue.c"
    glue.write_text(
        '#include <stddef.h>\n#include "risefly_refmodel.h"\n#include "risefly_robust.h"\n'
        "void run(long n, const double *Y, const double *UM, const double *lim, double *YM, double *UC, double *UA,"
        " double *ST) {\n"
        "  const rf_refmodel_params rp = RF_REFMODEL_PARAMS_INIT; rf_refmodel_state rs;\n"
        "  const rf_robust_params p = RF_ROBUST_PARAMS_INIT; rf_robust_state s; long k; int i;\n"
        "  rf_refmodel_reset(&rp, &rs); rf_robust_init(&p, &s);\n"
        "  for (k = 0; k < n; ++k) {\n"
        "    rf_refmodel_step(&rp, &rs, UM + k * RF_REFMODEL_NU, YM + k * 4, NULL);\n"
        "    rf_robust_step(&p, &s, Y + k * 4, YM + k * 4, NULL, UC + k * 4);\n"
        "    rf_robust_limit(&p, &s, Y + k * 4, YM + k * 4, UC + k * 4, lim, UA + k * 4);\n"
        "  }\n"
        "  for (i = 0; i < 13; ++i) ST[i] = ((const double *)&s)[i];\n}\n"
    )
    lib = tmp_path / "libglue.so"
    _cc([*STRICT, "-fPIC", "-shared", f"-I{res.directory}", str(glue), str(res.directory / "risefly_refmodel.c"),
         str(res.directory / "risefly_robust.c"), "-lm", "-o", str(lib)], tmp_path)  # fmt: skip
    n = 3000
    Y = np.ascontiguousarray(rec.y[:n])
    t_grid = np.arange(n) * sc.options.dt
    UM = np.ascontiguousarray(sc.reference.sample_inputs(t_grid))
    lim = np.ascontiguousarray(0.3 * np.abs(rec.u_cmd[:n]).max(axis=0))  # every channel saturates
    YM, UC, UA, ST = np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 4)), np.zeros(13)
    dp = ctypes.POINTER(ctypes.c_double)
    ctypes.CDLL(str(lib)).run(ctypes.c_long(n), *(a.ctypes.data_as(dp) for a in (Y, UM, lim, YM, UC, UA, ST)))
    # the same through the compiled flight sample
    ctrl = sc.controller
    nx, q = sc.plant.n, UM.shape[1]
    Mx = np.zeros((nx + q, nx + q))
    Mx[:nx, :nx], Mx[:nx, nx:] = sc.reference.A_m, sc.reference.B_m
    E = expm(Mx * sc.options.dt)
    Ad, Bd = np.ascontiguousarray(E[:nx, :nx]), np.ascontiguousarray(E[:nx, nx:])
    tag, params, state = kind_tag(ctrl.kind), ctrl.params(), ctrl.initial_state()
    xm = sc.reference.x_m0.copy()
    u, ua, ym, e, scratch, empty = np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(nx), np.empty(0)
    ym_k, uc_k, ua_k = np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 4))
    C = np.ascontiguousarray(sc.plant.C)
    Am, Bm, dt = sc.reference.A_m, sc.reference.B_m, sc.options.dt
    aw, saved = anti_windup_fields(ctrl), np.zeros(8)
    law = Law(params=params, state=state, limits=lim, anti_windup=aw)
    model = RefModel(A=Am, B=Bm, C=C, Ad=Ad, Bd=Bd)
    out = SampleBuffers(xm=xm, ref=empty, u=u, u_app=ua, ym=ym, e=e, nxt=scratch, saved=saved)
    for k in range(n):
        prev = UM[k - 1] if k else UM[0]
        inputs = SampleInputs(t=k * dt, dt=dt, y=Y[k], um=UM[k], um_prev=prev, xv=empty)
        flight_sample(tag, law, model, inputs, out)
        ym_k[k], uc_k[k], ua_k[k] = ym, u, ua
    assert np.any(ua_k != uc_k)  # the limits were active
    assert relative_difference(YM, ym_k) <= 1e-12
    assert relative_difference(UC, uc_k) <= 1e-12
    assert relative_difference(UA, ua_k) <= 1e-12
    np.testing.assert_allclose(ST, state[:13], rtol=1e-10, atol=1e-12)


@pytest.mark.skipif(arm_compiler() is None, reason="arm-none-eabi-gcc not installed")
@pytest.mark.parametrize("precision", ["float", "double"])
def test_cortex_m4_cross_compile(table72, precision, tmp_path):
    for name in CONTROLLERS:
        sc = table72[name][0]
        ex = generate(sc.controller, sc.options.dt, precision, sc.name)
        size = cortex_m4_size(ex, tmp_path)  # also checks sizeof the structs on the target
        assert 300 < size.code < 8000, size
        undefined = subprocess.run(
            ["arm-none-eabi-nm", "-u", str(tmp_path / f"{ex.base}_m4.o")], capture_output=True, text=True, check=True
        ).stdout.split()
        if precision == "float":  # the single-precision FPU does all the arithmetic
            assert not [s for s in undefined if s.startswith("__aeabi_d")], (name, undefined)


def test_cli_export_writes_verified_files(tmp_path):
    out = tmp_path / "c"
    proc = subprocess.run(
        [sys.executable, "-m", "risefly.cli", "export", "osprey", "--controller", "nn_robust,pid", "--out", str(out),
         "--json", "--vectors"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    payload = json.loads(proc.stdout)
    assert [r["controller"] for r in payload["controllers"]] == ["nn_robust", "pid"]
    for row in payload["controllers"]:
        assert row["max_rel_diff_vs_kernel"] <= DOUBLE_BOUND
        for f in row["files"]:
            assert (out / f).is_file()
    for f in ("risefly_refmodel.h", "risefly_refmodel.c", "nn_robust_inputs.csv", "pid_expected_u.csv"):
        assert (out / f).is_file()
    assert np.loadtxt(out / "nn_robust_inputs.csv", delimiter=",", skiprows=1).shape == (10001, 32)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["export", "osprey", "--controller", "lqr"], "controller 'lqr' cannot be exported to C"),
        (["export", "osprey", "--controller", "robust_selftuning"], "cannot be exported to C"),
        (["export", "osprey", "--controller", "nope"], "cannot be exported to C"),
        (["export", "no_such_scenario"], "unknown scenario"),
    ],
)
def test_cli_export_refuses_with_one_line(argv, message, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_export_refuses_a_python_nonlinear_term(tmp_path):
    import dataclasses

    sc = load_scenario("osprey")
    sc.plant = dataclasses.replace(sc.plant, extra_f=lambda x, t: 0.0 * x)
    with pytest.raises(InputError, match="arbitrary Python nonlinear term"):
        export_scenario(sc, out=tmp_path)
    assert not any(tmp_path.iterdir())


def test_simulate_backend_c_matches_numba(capsys):
    argv = ["simulate", "osprey", "--controller", "nn_robust", "--horizon", "0.5", "--json"]
    assert main(argv) == 0
    a = json.loads(capsys.readouterr().out)
    assert main([*argv, "--backend", "c"]) == 0
    b = json.loads(capsys.readouterr().out)
    for key in ("rms_error", "rms_input"):
        for sig, v in a["metrics"][key].items():
            assert abs(b["metrics"][key][sig] - v) <= 1e-9 * abs(v), (key, sig)


@pytest.mark.slow
def test_fly_backend_c_matches_the_kernel_in_jsbsim():
    """risefly fly --backend c: the exported reference model, controller and limits fly the c172p."""
    from risefly.fdm import fly

    gains = {"name": "robust", "K": 1.0, "beta": 1.0, "Lambda": 2.0, "sign_function": "tanh", "tanh_gain": 5.0}
    a = fly("c172p", "robust", horizon=2.0, gains=gains)
    b = fly("c172p", "robust", horizon=2.0, gains=gains, backend="c")
    assert a.record.ok and b.record.ok and b.record.t.size == a.record.t.size == 201
    assert relative_difference(b.record.u_cmd, a.record.u_cmd) <= DOUBLE_BOUND
    assert relative_difference(b.record.y_m, a.record.y_m) <= DOUBLE_BOUND
    assert np.abs(a.record.u_cmd).max() > 0


def test_write_failure_is_one_line_error(tmp_path, capsys):
    (tmp_path / "risefly_refmodel.h").mkdir()  # the file cannot be written: a directory is in the way
    assert main(["export", "osprey", "--out", str(tmp_path), "--no-verify"]) == 2
    err = capsys.readouterr().err
    assert f"cannot write into {tmp_path}" in err and err.count("\n") == 1


def test_unwritable_compile_cache_is_one_line_error(tmp_path, monkeypatch):
    blocker = tmp_path / "cache"
    blocker.write_text("a file where the cache directory should be")
    monkeypatch.setenv("RISEFLY_C_CACHE", str(blocker))
    sc = load_scenario("osprey")
    with pytest.raises(InputError, match="cannot write the C cache .*RISEFLY_C_CACHE"):
        CController(sc.controller, sc.options.dt)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_c_structs_follow_the_declared_layouts(table72, name):
    """Each C field is the declared layout's field of the same name, with the kernel's values.

    The state struct's mirrored members are the state layout, field by field; the parameter
    struct holds every parameter field except the counts that became #define sizes (npairs, nb).
    """
    ctl = table72[name][0].controller
    lay = generate(ctl, 1e-3).layout
    dims = ctl.dims()
    assert [(f.name, f.count) for f in lay.state] == list(ctl.state_layout.sizes(dims).items())
    declared = ctl.param_layout.unpack(ctl.params(), dims)._asdict()
    ours = {f.name: f for f in lay.params}
    assert set(declared) - set(ours) <= {"npairs", "nb"}
    for fname, f in ours.items():
        np.testing.assert_array_equal(np.ravel(declared[fname]), f.values.astype(float), err_msg=fname)
    for size_name, define in (("npairs", "NPAIRS"), ("nb", "NB")):
        if size_name in declared:
            assert declared[size_name] == lay.sizes[define][0]


def test_flight_sample_bound_to_fixed_arrays_equals_sample_and_resets():
    """CFlightSample.bind (the rig loop's per-tick call) computes what sample() does, bit for bit."""
    from risefly.export.binding import CFlightSample

    sc = load_scenario("osprey")
    ref, m, n = sc.reference, sc.plant.m, sc.reference.n
    lim = np.full(m, 0.3)
    um = np.ascontiguousarray(ref.sample_inputs(np.arange(300) * sc.options.dt))
    rng = np.random.default_rng(5)
    Y = rng.normal(0.0, 0.05, (300, m))
    outs = []
    for bound in (False, True):
        fs = CFlightSample(sc.controller, ref, sc.plant.C, sc.options.dt)
        y, xm, ym, u, ua = np.zeros(m), np.zeros(n), np.zeros(m), np.zeros(m), np.zeros(m)
        at = fs.bind(y, lim, xm, ym, u, ua)
        rows = []
        for k in range(300):
            y[:] = Y[k]
            if bound:
                at(um.ctypes.data + k * um.strides[0])
            else:
                fs.sample(y, um[k], lim, xm, ym, u, ua)
            rows.append(np.concatenate([u, ua, ym, xm]))
            if k == 149:  # reset halfway: both variants restart from the initial state alike
                fs.reset()
        outs.append(np.array(rows))
    np.testing.assert_array_equal(outs[0], outs[1])
    assert np.abs(outs[1][:, :m]).max() > 0
    with pytest.raises(ValueError, match="C-contiguous float64"):
        fs.bind(np.zeros((m, 2))[:, 0], lim, xm, ym, u, ua)


def test_a_scenario_name_cannot_leave_the_c_comment(tmp_path):
    """The scenario name is the one user string in the generated C: it must stay inside its comments."""
    import subprocess

    from risefly.export.exporter import generate_refmodel
    from risefly.export.generator import comment_text, generate

    evil = 'x */ int injected = 1; /* "\n#include <stdio.h>\u00e9'
    assert comment_text(evil) == 'x * / int injected = 1; / * "?#include <stdio.h>?'
    assert "*/" not in comment_text("a*/*/b") and "/*" not in comment_text("a/**/b")
    sc = load_scenario("osprey", {"name": evil})
    header = generate(sc.controller, sc.options.dt, "double", sc.name).header
    rh, rc = generate_refmodel(sc)
    for text in (header, rh, rc):
        assert "int injected" not in text.replace("* / int injected", "")
        assert "\n#include <stdio.h>" not in text
    (tmp_path / "h.h").write_text(header)
    (tmp_path / "t.c").write_text('#include "h.h"\nint main(void) { return 0; }\n')
    out = subprocess.run(["cc", "-std=c99", "-fsyntax-only", "-Werror", str(tmp_path / "t.c")], capture_output=True,
                         text=True)  # fmt: skip
    assert out.returncode == 0, out.stderr


def _identifiers(folder: Path) -> set[str]:
    """Every identifier of the C under ``folder`` once comments are gone (``cc -fpreprocessed -E``)."""
    seen: set[str] = set()
    for path in sorted(folder.glob("*.[ch]")):
        out = subprocess.run(["cc", "-fpreprocessed", "-dD", "-E", "-P", str(path)], capture_output=True, text=True,
                             check=True)  # fmt: skip
        code = re.sub(r'"(\\.|[^"\\])*"', '""', out.stdout)  # string literals (the #include names) are not symbols
        seen |= set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", code))
    return seen


def test_no_scenario_string_becomes_code_in_the_exported_c(tmp_path):
    """Names from a colleague's scenario file stay text: the C of a hostile file declares what a plain one does."""
    import tomllib
    from importlib import resources

    from risefly.tuning import write_scenario

    shipped = tomllib.loads((resources.files("risefly") / "scenarios" / "osprey.toml").read_text())
    evil = "x */ int injected_global = 1; /* y\n#define rf_step evil"
    folders = {}
    for label, name in (("plain", "plain"), ("hostile", evil)):
        scen = tmp_path / f"{label}.toml"
        write_scenario({**shipped, "name": name, "description": evil}, scen)
        out = tmp_path / f"c-{label}"
        res = subprocess.run([sys.executable, "-m", "risefly.cli", "export", str(scen), "--controller", "all", "--out",
                              str(out), "--no-verify"], capture_output=True, text=True, timeout=600)  # fmt: skip
        assert res.returncode == 0, res.stderr[-2000:]
        folders[label] = out
    plain, hostile = _identifiers(folders["plain"]), _identifiers(folders["hostile"])
    assert "injected_global" not in hostile and "evil" not in hostile
    assert hostile == plain  # not one symbol more: every user string stayed inside a comment
    for src in folders["hostile"].glob("*.c"):
        res = subprocess.run(["cc", "-std=c99", "-pedantic", "-Werror", "-Wall", "-fsyntax-only",
                              f"-I{folders['hostile']}", str(src)], capture_output=True, text=True)  # fmt: skip
        assert res.returncode == 0, res.stderr
