"""Processor-in-the-loop on QEMU's mps2-an386: real firmware, real cross compiler, real pty.

End to end: the twin rotor (robust, double) and the Osprey (nn_robust, float) close the loop with
the emulated M4 and match the host replay within the stated bounds. Faults are made to happen
through the emulated UART: the host falls silent (watchdog), sends corrupted frames (CRC) or a
NaN measurement (non-finite command). QEMU is killed mid-run, and Ctrl-C'd, and must leave no
process behind.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from risefly.cli import main
from risefly.errors import RiseflyError
from risefly.pil import frames as fr
from risefly.pil.firmware import Firmware, build_firmware
from risefly.pil.host import Session
from risefly.scenario import load_scenario
from signal_util import sigint_as_in_a_terminal

HAVE_TOOLS = shutil.which("qemu-system-arm") is not None and shutil.which("arm-none-eabi-gcc") is not None
needs_qemu = pytest.mark.skipif(
    not HAVE_TOOLS,
    reason="needs qemu-system-arm and arm-none-eabi-gcc "
    "(Debian: apt-get install qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi)",
)
CLI = [sys.executable, "-m", "risefly.cli", "pil"]


def qemu_pids(marker: str) -> list[int]:
    """PIDs of running qemu-system-arm processes whose command line contains ``marker``."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if "qemu-system-arm" in cmd and marker in cmd and state != "Z":
            out.append(int(d.name))
    return out


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A private build cache: every firmware (and so every QEMU command line) names this folder."""
    monkeypatch.setenv("RISEFLY_C_CACHE", str(tmp_path))
    return tmp_path


def test_frames_round_trip_and_crc():
    assert fr.crc16(b"123456789") == 0x6F91  # the rig protocol's CRC-16/MCRF4XX check value
    a = fr.encode(fr.MEASUREMENT, 7, [1.5, -2.0, math.inf], flags=1, aux=9)
    bad = bytearray(a)
    bad[20] ^= 0x10
    dec = fr.Decoder()
    got = dec.feed(b"\x00\xa5" + bytes(bad) + a[:5]) + dec.feed(a[5:])
    assert got == [fr.Frame(fr.MEASUREMENT, 1, 7, 9, (1.5, -2.0, math.inf))]
    assert dec.bad >= 1


@needs_qemu
def test_twin_rotor_robust_double_end_to_end(cache, capsys):
    code = main(["pil", "twin_rotor_rig", "--controller", "robust", "--duration", "2", "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    p = json.loads(out.out)
    assert p["samples"] == 1001 and p["status"] == "ok"
    r = p["replay"]
    assert r["bound"] == 1e-12 and r["ok"]
    assert max(r["max_rel_diff"].values()) <= 1e-12
    # the PIL loop tracks as the host's loop does (the firmware's exact-ZOH y_m is the only difference)
    for name, rms in p["metrics"]["simulate_c"]["rms_error"].items():
        assert p["metrics"]["pil"]["rms_error"][name] == pytest.approx(rms, rel=0.25, abs=1e-3)
    ins = p["instructions"]
    assert 0 < ins["reference_model"]["mean"] < ins["tick"]["mean"]
    assert 0 < ins["controller"]["mean"] < ins["tick"]["mean"]
    assert ins["tick"]["steps"] == 1001
    assert 0 < p["stack"]["used"] < p["stack"]["reserved"]
    assert p["image"]["flash"] > 1000 and p["frames"]["bad_crc"] == 0
    assert qemu_pids(str(cache)) == []


@needs_qemu
def test_osprey_nn_robust_float_end_to_end(cache):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    cmd = [*CLI, "osprey", "--controller", "nn_robust", "--precision", "float", "--duration", "1.5", "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    p = json.loads(proc.stdout)
    assert p["precision"] == "float" and p["samples"] == 1501
    assert p["replay"]["bound"] == 2e-5 and p["replay"]["ok"]
    for name, rms in p["metrics"]["simulate_c"]["rms_error"].items():
        assert p["metrics"]["pil"]["rms_error"][name] == pytest.approx(rms, rel=0.25, abs=1e-3)
    assert p["instructions"]["tick"]["fits"] == {"1000Hz": True, "500Hz": True}
    assert qemu_pids(str(cache)) == []


def _values(sc, y):
    return [*y, *np.zeros(sc.reference.B_m.shape[1]), *np.full(sc.plant.m, 24.0)]


@needs_qemu
def test_watchdog_fires_after_silence_latches_and_idle_waits_do_not_trip_it(cache):
    sc = load_scenario("twin_rotor_rig")
    fw = build_firmware(sc, "double", watchdog_ms=200)
    with Session(fw) as s:
        time.sleep(0.6)  # before the first frame the watchdog is not armed: a slow host start is no fault
        for k in range(5):
            if k:
                time.sleep(0.05)  # idle in WFI for well under the timeout
            ans = s.exchange(_values(sc, [0.1, 0.2]))
            t_last = time.monotonic()
            assert ans.kind == fr.COMMAND and ans.flags == 0
        wd = s.next_frame(5.0)  # the host falls silent: the firmware speaks up on its own
        waited = time.monotonic() - t_last
        assert wd is not None and wd.kind == fr.COMMAND and wd.flags & fr.FLAG_WATCHDOG
        assert wd.values[:2] == (0.0, 0.0)
        # the wait was counted on the virtual clock, which runs in real time while the core sleeps
        assert waited >= 0.18
        ans = s.exchange(_values(sc, [0.1, 0.2]))  # latched: valid frames get the safe output
        assert ans.flags & fr.FLAG_WATCHDOG and ans.values[:4] == (0.0, 0.0, 0.0, 0.0)
        assert s.stats()["watchdog_latched"] == 1.0
    assert qemu_pids(str(cache)) == []


@needs_qemu
def test_corrupted_frames_are_rejected_and_the_next_valid_one_is_answered(cache):
    sc = load_scenario("twin_rotor_rig")
    fw = build_firmware(sc, "double")
    m = sc.plant.m
    with Session(fw) as s:
        good = fr.encode(fr.MEASUREMENT, 0, _values(sc, [0.1, 0.2]))
        bad = bytearray(good)
        bad[fr.HEADER + 3] ^= 0x01  # one flipped payload bit
        s.send_raw(bytes(bad))
        assert s.next_frame(0.5) is None  # no answer to a bad frame
        s.send_raw(b"\x13\xa5\x00" + good)  # garbage, then a valid frame: found again
        ans = s.next_frame(5.0)
        assert ans is not None and ans.kind == fr.COMMAND and ans.flags == 0
        assert ans.values[3 * m + 2] == 1.0  # its bad-CRC counter
        st = s.stats()
        assert st["bad_crc"] == 1.0 and st["frames_ok"] == 2.0


@needs_qemu
def test_non_finite_command_gives_the_safe_output(cache):
    sc = load_scenario("twin_rotor_rig")
    fw = build_firmware(sc, "float")
    m = sc.plant.m
    with Session(fw) as s:
        s.exchange(_values(sc, [0.1, 0.2]))
        ans = s.exchange(_values(sc, [0.1, 0.2]))
        assert ans.flags == 0 and ans.values[0] != 0.0
        ans = s.exchange(_values(sc, [math.nan, 0.2]))
        assert ans.flags & fr.FLAG_NONFINITE
        assert not math.isfinite(ans.values[m])  # the command was NaN ...
        assert ans.values[:m] == (0.0, 0.0)  # ... what is applied is the safe output
    assert qemu_pids(str(cache)) == []


@needs_qemu
def test_a_qemu_that_cannot_boot_is_a_one_line_runtime_fault(cache):
    elf = cache / "not-an-elf"
    elf.write_bytes(b"\x7fELF nonsense")
    fw = build_firmware(load_scenario("twin_rotor_rig"), "double")
    bogus = Firmware(elf, fw.exported, "double", 0, 0, 0, 250)
    with pytest.raises(RiseflyError) as info:
        Session(bogus, boot_timeout=2.0)
    assert info.value.exit_code == 1 and "\n" not in str(info.value)
    assert qemu_pids(str(cache)) == []


def _start_long_run(cache: Path) -> tuple[subprocess.Popen, int]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "RISEFLY_C_CACHE": str(cache)}
    proc = subprocess.Popen(
        [*CLI, "twin_rotor_rig", "--duration", "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=sigint_as_in_a_terminal,
    )
    deadline = time.monotonic() + 120
    while not (pids := qemu_pids(str(cache))):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.1)
    time.sleep(1.5)  # mid-run: hundreds of samples exchanged
    return proc, pids[0]


@needs_qemu
def test_killing_qemu_mid_run_is_one_line_exit_1_and_leaves_nothing(cache):
    proc, pid = _start_long_run(cache)
    os.kill(pid, signal.SIGKILL)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("risefly: error: QEMU stopped mid-run"), err
    assert qemu_pids(str(cache)) == []


@needs_qemu
def test_ctrl_c_stops_qemu(cache):
    proc, _ = _start_long_run(cache)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert qemu_pids(str(cache)) == []


def _path_without(tmp_path: Path, drop: str) -> str:
    """A PATH with the tools the PIL run needs, except ``drop``."""
    bin_dir = tmp_path / f"bin-no-{drop}"
    bin_dir.mkdir()
    for tool in ("qemu-system-arm", "arm-none-eabi-gcc", "arm-none-eabi-size", "cc"):
        where = shutil.which(tool)
        if tool != drop and where:
            (bin_dir / tool).symlink_to(where)
    return str(bin_dir)


@needs_qemu
@pytest.mark.parametrize(
    ("argv", "drop", "needle"),
    [
        (["twin_rotor_rig"], "qemu-system-arm", "apt-get install qemu-system-arm"),
        (["twin_rotor_rig"], "arm-none-eabi-gcc", "apt-get install gcc-arm-none-eabi"),
        (["twin_rotor_rig", "--controller", "lqr"], None, "'lqr' cannot be exported to C: it reads the plant state x"),
        (["osprey_high_disturbance"], None, "remove [disturbance]"),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, monkeypatch, capsys, argv, drop, needle):
    monkeypatch.setenv("RISEFLY_C_CACHE", str(tmp_path / "cache"))
    if drop:
        monkeypatch.setenv("PATH", _path_without(tmp_path, drop))
        monkeypatch.delenv("CC", raising=False)
    code = main(["pil", *argv, "--duration", "0.1"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and needle in err, err


def _reproduce_pil(tmp_path, env):
    out = tmp_path / "report"
    res = subprocess.run([sys.executable, "-m", "risefly.cli", "reproduce", "--only", "7.2-pil", "--quick",
                          "--out", str(out)], env=env, capture_output=True, text=True, timeout=600)  # fmt: skip
    return res, json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None


def test_reproduce_skips_the_pil_study_in_one_line_without_qemu(tmp_path):
    env = {**os.environ, "PATH": _path_without(tmp_path, "qemu-system-arm"), "PYTHONPATH": os.pathsep.join(sys.path)}
    res, summary = _reproduce_pil(tmp_path, env)
    assert res.returncode == 0, res.stderr[-2000:]  # a missing tool is not a failed report
    lines = [ln for ln in res.stderr.splitlines() if "7.2-pil skipped" in ln]
    assert lines == ["risefly: study 7.2-pil skipped: qemu-system-arm is not installed (Debian: apt-get install "
                     "qemu-system-arm)"]  # fmt: skip
    (study,) = summary["studies"]
    assert study["skipped"] and not study["error"] and summary["counts"]["skipped_studies"] == ["7.2-pil"]
    assert "skipped: qemu-system-arm is not installed" in (tmp_path / "report" / "index.html").read_text()
