"""A user's own control law, in a module outside risefly's source tree, named by import path.

The module (about 30 lines: a PI law with a deadzone on the error and a leaky integral) is written to
a temporary folder put on PYTHONPATH; nothing in risefly names it. It is driven through the CLI in
real processes: ``simulate``, ``check``, ``montecarlo`` (on a real Dask LocalCluster, whose worker
processes import the law by the same path), ``rig run`` against the emulator, and ``export`` (its
C translated from its kernel, compiled strictly and verified against the kernel). The registry
assigns its tag.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rig_util import Emulator, rig_scenario, run_rig
from risefly.export.binding import compiler
from risefly.rig.log import read_log
from risefly.rig.replay import replay

#: The law of the docs' how-to (docs/howto/examples/my_laws.py), as a user writes it, plus what the
#: tests need: a ``kind`` the registry must ignore (one that numba could not even compile as a tag) and
#: a class that is not a controller.
LAW = (Path(__file__).resolve().parent.parent / "docs" / "howto" / "examples" / "my_laws.py").read_text().replace(
    '    name = "deadzone_pi"\n', '    name = "deadzone_pi"\n    kind = 9177\n'
) + "\n\nclass NotALaw:\n    pass\n"
PATH = "my_laws:DeadzonePI"


@pytest.fixture(scope="module")
def law_env(tmp_path_factory):
    folder = tmp_path_factory.mktemp("user_laws")
    (folder / "my_laws.py").write_text(LAW)
    dist = folder / "my_laws_pkg-1.0.dist-info"  # an installed package's metadata, declaring the law
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-laws-pkg\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[risefly.controllers]\ndeadzone_ep = my_laws:DeadzonePI\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(folder), *sys.path])}
    env.pop("RISEFLY_CONTROLLERS", None)
    return env


def _cli(env, *argv, timeout=600):
    return subprocess.run([sys.executable, "-m", "risefly.cli", *argv], env=env, capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip


@pytest.mark.slow
def test_simulate_and_check_fly_a_law_named_by_import_path(law_env, tmp_path):
    res = _cli(law_env, "simulate", "osprey", "--controller", PATH, "--horizon", "2", "--json")
    assert res.returncode == 0, res.stderr[-2000:]
    doc = json.loads(res.stdout)
    assert doc["status"] == "ok" and doc["controller"] == "deadzone_pi"
    rms = doc["metrics"]["rms_error"]
    assert all(np.isfinite(v) for v in rms.values())
    chk = _cli(law_env, "check", "osprey", "--controller", PATH)
    assert chk.returncode in (0, 1), chk.stderr[-2000:]  # 1: warnings found; never an error
    assert "not checked: controller deadzone_pi (my_laws)" in chk.stdout  # the law was built, and said so


@pytest.mark.slow
def test_montecarlo_on_dask_workers_that_import_the_law_by_its_path(law_env, tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    # a worker must be able to import the law, as on any cluster: Dask's local workers take this sys.path
    monkeypatch.syspath_prepend(law_env["PYTHONPATH"].split(os.pathsep)[0])
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:  # fmt: skip
        res = _cli(law_env, "montecarlo", "osprey_montecarlo", "--controller", PATH, "--draws", "8", "--horizon",
                   "1", "--chunk-size", "1000", "--scheduler", cluster.scheduler_address, "--out",
                   str(tmp_path / "mc"), "--json", "--no-progress")  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    from risefly.montecarlo import store

    assert list(json.loads(res.stdout)["controllers"]) == ["deadzone_pi"]
    table = store.read_results(tmp_path / "mc" / "deadzone_pi")
    assert len(table) == 8 and np.isfinite(table["J"]).all()


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["numba", "c"])
def test_rig_run_flies_the_law_against_the_emulator(law_env, tmp_path, monkeypatch, backend):
    monkeypatch.setenv("PYTHONPATH", law_env["PYTHONPATH"])  # rig_util starts the processes with os.environ
    monkeypatch.syspath_prepend(law_env["PYTHONPATH"].split(os.pathsep)[0])  # and the replay runs here
    monkeypatch.delenv("RISEFLY_CONTROLLERS", raising=False)  # the replay's resolve names the module there: undone
    scen = rig_scenario(tmp_path, rate=200.0, arm_after=20)
    emu = Emulator(scen, tmp_path, "--lockstep")  # the law is under test here, not the machine's timing
    log = tmp_path / "run.rflog"
    try:
        res = run_rig(
            scen,
            emu.address,
            "--lockstep",
            "--controller",
            PATH,
            "--duration",
            "2",
            "--log",
            str(log),
            "--backend",
            backend,
        )  # c: the law's kernel translated to C, compiled, stepped by the tick
    finally:
        emu.stop()
    assert res.returncode == 0, res.stderr[-2000:]
    header, data = read_log(log)
    assert header["scenario"]["controller"]["name"] == PATH and data.shape[0] > 0.8 * 2 * 200
    assert header["backend"] == backend
    assert replay(log)["mismatches"] == 0  # the replay rebuilt the law from its path, bit for bit


@pytest.mark.skipif(compiler() is None, reason="no C compiler on this machine")
def test_export_translates_the_law_into_strict_c_equal_to_its_kernel(law_env, tmp_path):
    """No one wrote C for this law: the exporter translates its kernel; double equals it within 1e-12."""
    out = tmp_path / "c"
    res = _cli(law_env, "export", "osprey", "--controller", PATH, "--out", str(out), "--json")
    assert res.returncode == 0, res.stderr[-2000:]
    (row,) = json.loads(res.stdout)["controllers"]
    assert row["controller"] == "deadzone_pi" and row["max_rel_diff_vs_kernel"] <= 1e-12, row
    src = out / "risefly_deadzone_pi.c"
    assert "static void deadzone_pi_step(" in src.read_text()
    for precision in ("double", "float"):
        if precision == "float":
            res = _cli(law_env, "export", "osprey", "--controller", PATH, "--out", str(out), "--precision", "float",
                       "--no-verify")  # fmt: skip
            assert res.returncode == 0, res.stderr[-2000:]
        flags = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", "-Wdouble-promotion"]
        proc = subprocess.run(["cc", *flags, "-c", str(src), "-o", str(tmp_path / f"{precision}.o")],
                              capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("qemu-system-arm") is None or shutil.which("arm-none-eabi-gcc") is None,
                    reason="needs qemu-system-arm and gcc-arm-none-eabi (see the PIL how-to)")  # fmt: skip
def test_pil_flies_the_translated_law_on_the_emulated_cortex_m4(law_env, tmp_path):
    env = {**law_env, "RISEFLY_C_CACHE": str(tmp_path / "c")}
    res = _cli(env, "pil", "twin_rotor_rig", "--controller", PATH, "--duration", "0.5", "--json")
    assert res.returncode == 0, res.stderr[-2000:]
    doc = json.loads(res.stdout)
    assert doc["status"] == "ok" and doc["replay"]["ok"] and max(doc["replay"]["max_rel_diff"].values()) <= 1e-12


def test_bad_paths_are_one_line_errors(law_env):
    bad = (("no_such_module:X", "does not import"), ("my_laws:Missing", "has no such class"),
           ("my_laws:NotALaw", "is not a risefly controller"), ("nonsense", "unknown controller"))  # fmt: skip
    for path, words in bad:
        res = _cli(law_env, "simulate", "osprey", "--controller", path, "--horizon", "0.1")
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and words in res.stderr, (path, res.stderr)


def test_the_registry_assigns_the_tag_and_an_edit_changes_it(law_env, tmp_path):
    probe = (
        "import risefly.controllers.registry as r, risefly.controllers.dispatch as d\n"
        f"cls = r.resolve({PATH!r})\n"
        "print(cls.kind, len(d.kind_tag(cls.kind)), d.kind_tag(cls.kind).count(0.0) > 0)\n"
    )
    one = subprocess.run([sys.executable, "-c", probe], env=law_env, capture_output=True, text=True, check=True)
    kind, length, has_float = one.stdout.split()
    assert int(kind) > 1 << 24 and int(kind) != 9177 and length == "24" and has_float == "True"
    again = subprocess.run([sys.executable, "-c", probe], env=law_env, capture_output=True, text=True, check=True)
    assert again.stdout == one.stdout  # the same in every process: the cache can be shared
    folder = tmp_path / "edited"
    folder.mkdir()
    (folder / "my_laws.py").write_text(LAW.replace("leak=0.05", "leak=0.06"))
    env = {**law_env, "PYTHONPATH": os.pathsep.join([str(folder), *sys.path])}
    edited = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True)
    assert edited.stdout.split()[0] != kind  # new source, new tag: never the cached code of the old one


def test_a_package_declares_its_law_as_an_entry_point(law_env):
    res = _cli(law_env, "simulate", "osprey", "--controller", "deadzone_ep", "--horizon", "0.5", "--json")
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout)["controller"] == "deadzone_pi"
