"""Every fault of ``risefly rig run``, made to happen against the emulator over a real pseudo-terminal.

Each test measures the host's reaction from the device side: the emulator timestamps (CLOCK_MONOTONIC,
shared by the processes) every frame it sends and every command it receives.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from rig_util import Emulator, commands, first_safe_after, one_line_reason, rig_scenario, run_rig, start_rig, wait_armed
from risefly.rig.log import read_log
from risefly.rig.replay import replay

RATE = 200.0
T_NS = 1e9 / RATE
#: Measured at the device, a reaction includes the two pty hand-overs (bad frame in, safe command out),
#: which the runner cannot shorten: the kernel hands pty data over in a worker (p99 160 us, max 5.8 ms
#: measured on this machine). "Within one period of the moment the fault became detectable" is
#: checked as one period plus this allowance for the link.
LINK_NS = 1e6
K = 5  # silent_ticks
#: The overrun budget of the overrun test. The others run with no budget: a shared virtual machine's
#: host stalls the vCPU for 30-45 ms now and then (bench_rig's bare loop measures it), which at 200 Hz
#: spends 5 ticks, and a test of another fault must see that fault, not an overrun.
OVERRUN_BUDGET = 5


def _scenario(tmp, budget):
    return rig_scenario(
        tmp, rate=RATE, arm_after=20, stop_hold=0.1, silent_ticks=K, max_bad_frames=3, max_missed_ticks=budget
    )


@pytest.fixture(scope="module")
def scen(tmp_path_factory):
    return _scenario(tmp_path_factory.mktemp("rigfaults"), 10**9)


@pytest.fixture(scope="module")
def scen_budget(tmp_path_factory):
    return _scenario(tmp_path_factory.mktemp("rigoverrun"), OVERRUN_BUDGET)


def _fault_run(scen, tmp_path, fault, *run_args):
    emu = Emulator(scen, tmp_path, "--fault", fault)
    log = tmp_path / "run.rflog"
    try:
        res = run_rig(scen, emu.address, "--duration", "5", "--log", str(log), *run_args)
    finally:
        events = emu.stop()
    return res, events, log


def _check_log(log):
    header, data = read_log(log)
    assert data.shape[0] > 0.2 * RATE  # it reads back to its last flush (the end of the run here)
    assert (data[:, 4] == 2).any()  # the FAULT state was logged
    return header, data


def _sent(events, kind):
    """Frames sent with fault ``kind``, each with ``t`` replaced by the time its write returned."""
    tx = {e["seq"]: e["t"] for e in events if e["ev"] == "tx"}
    return [
        dict(e, t=tx[e["seq"]])
        for e in events
        if e["ev"] == "meas" and kind in e["fault"].split(",") and e["sent"] and e["seq"] in tx
    ]


@pytest.mark.parametrize(
    ("fault", "words"),
    [
        ("wrong:at=0.3,channel=0,value=nan", "outside its range"),
        ("wrong:at=0.3,channel=1,value=80", "yaw_rate = 80"),
    ],
)
def test_bad_measurement_safe_within_one_period(scen, tmp_path, fault, words):
    res, events, log = _fault_run(scen, tmp_path, fault)
    assert res.returncode == 1
    assert words in one_line_reason(res.stderr)
    t_fault = _sent(events, "wrong")[0]["t"]  # detectable once sent
    safe = first_safe_after(events, t_fault)
    assert safe["t"] - t_fault <= T_NS + LINK_NS, (safe["t"] - t_fault) / 1e6
    assert any(c["armed"] for c in commands(events) if c["t"] < t_fault)
    _check_log(log)


def test_silent_link_safe_within_k_plus_one_periods(scen, tmp_path):
    res, events, log = _fault_run(scen, tmp_path, "off:at=0.3")
    assert res.returncode == 1 and "link silent" in one_line_reason(res.stderr)
    first_off = min(e["seq"] for e in events if e["ev"] == "meas" and e["fault"] == "off")
    (last,) = [e["t"] for e in events if e["ev"] == "tx" and e["seq"] == first_off - 1]  # the last frame written
    safe = first_safe_after(events, last)
    # k periods of silence counted from the tick that read the last frame (at most one period after it
    # was written), plus the link allowance every other fault test has: the last frame's own hand-over
    # to the host can push it past its tick (measured 30.13 ms = 6 T + 0.13 ms on a loaded CI machine)
    assert safe["t"] - last <= (K + 1) * T_NS + LINK_NS, (safe["t"] - last) / 1e6
    _check_log(log)


def test_bad_frames_in_a_row_safe_within_one_period(scen, tmp_path):
    res, events, log = _fault_run(scen, tmp_path, "corrupt:at=0.3")
    assert res.returncode == 1 and "bad frames in a row" in one_line_reason(res.stderr)
    third = _sent(events, "corrupt")[2]["t"]  # max_bad_frames = 3
    safe = first_safe_after(events, third)
    assert safe["t"] - third <= T_NS + LINK_NS, (safe["t"] - third) / 1e6
    _check_log(log)


def test_garbage_burst_counts_as_bad_frames(scen, tmp_path):
    res, events, log = _fault_run(scen, tmp_path, "garbage:at=0.3,for=0.5")
    assert res.returncode == 1 and "bad frames in a row" in one_line_reason(res.stderr)
    third = _sent(events, "garbage")[2]["t"]
    assert first_safe_after(events, third)["t"] - third <= T_NS + LINK_NS


def test_non_finite_controller_output(tmp_path):
    # a finite measurement of 1e307 (raw 1e7 at a scale of 1e300) inside a huge range: (K + 1) e overflows
    scen = rig_scenario(
        tmp_path,
        rate=RATE,
        arm_after=20,
        stop_hold=0.1,
        controller={"K": 30.0},
        measurements=[{"scale": 1e300, "range": [-1.7e308, 1.7e308]}, {}],
    )
    res, events, log = _fault_run(scen, tmp_path, "wrong:at=0.3,channel=0,value=1e307")
    assert res.returncode == 1 and "controller output non-finite" in one_line_reason(res.stderr)
    t_fault = _sent(events, "wrong")[0]["t"]
    assert first_safe_after(events, t_fault)["t"] - t_fault <= T_NS + LINK_NS
    _check_log(log)


def test_overrun_budget(scen_budget, tmp_path):
    scen = scen_budget
    emu = Emulator(scen, tmp_path)
    log = tmp_path / "run.rflog"
    try:
        proc = start_rig(scen, emu.address, "--duration", "5", "--log", str(log))
        wait_armed(emu, after_s=0.3)
        os.kill(proc.pid, signal.SIGSTOP)  # the host stalls for 12 periods (budget: 5), under the 100 ms watchdog
        time.sleep(0.06)
        t_cont = time.monotonic_ns()
        os.kill(proc.pid, signal.SIGCONT)
        _, err = proc.communicate(timeout=30)
    finally:
        events = emu.stop()
    assert proc.returncode == 1 and "overrun budget spent" in one_line_reason(err)
    assert first_safe_after(events, t_cont)["t"] - t_cont <= T_NS + LINK_NS
    assert not [e for e in events if e["ev"] == "watchdog"]
    _check_log(log)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_safely(scen, tmp_path, sig):
    emu = Emulator(scen, tmp_path)
    log = tmp_path / "run.rflog"
    try:
        proc = start_rig(scen, emu.address, "--duration", "5", "--log", str(log))
        wait_armed(emu, after_s=0.3)
        t_sig = time.monotonic_ns()
        os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=30)
    finally:
        events = emu.stop()
    assert proc.returncode == 1 and f"stopped by {sig.name}" in one_line_reason(err)
    safe = first_safe_after(events, t_sig)
    assert safe["t"] - t_sig <= T_NS + LINK_NS, (safe["t"] - t_sig) / 1e6
    # the safe command keeps streaming for stop_hold (0.1 s) before the exit
    assert commands(events)[-1]["t"] - safe["t"] >= 0.08e9
    _check_log(log)


def test_disconnect_link_lost_and_device_watchdog(scen, tmp_path):
    res, events, log = _fault_run(scen, tmp_path, "disconnect:at=0.3")
    assert res.returncode == 1
    reason = one_line_reason(res.stderr)
    assert "link lost" in reason or "link silent" in reason
    (wd,) = [e for e in events if e["ev"] == "watchdog"]
    assert wd["applied"] == [0.0, 0.0] and wd["t"] - wd["last_cmd"] <= 0.1e9 + 2 * T_NS
    _check_log(log)


def test_full_disk_stops_safely(scen, tmp_path):
    emu = Emulator(scen, tmp_path)
    try:
        res = run_rig(scen, emu.address, "--duration", "5", "--log", "/dev/full")
    finally:
        events = emu.stop()
    assert res.returncode == 1 and "No space left on device" in one_line_reason(res.stderr)
    assert commands(events) and not any(c["armed"] for c in commands(events))


def test_kill_9_device_watchdog_and_log_replays(scen, tmp_path):
    emu = Emulator(scen, tmp_path)
    log = tmp_path / "run.rflog"
    try:
        proc = start_rig(scen, emu.address, "--duration", "10", "--log", str(log))
        wait_armed(emu, after_s=1.0)
        assert proc.poll() is None, f"the runner stopped before the kill: {proc.communicate()[1]}"
        t_kill = time.monotonic_ns()
        proc.kill()
        proc.wait(timeout=10)
        time.sleep(0.3)
    finally:
        events = emu.stop()
    (wd,) = [e for e in events if e["ev"] == "watchdog"]
    cmds = commands(events)
    last_cmd = max(c["t"] for c in cmds)
    assert wd["last_cmd"] == last_cmd
    # No tick after the kill. The device's arrival times cannot tell it (a busy machine has delivered a
    # command sent before the kill 15 ms after it), so each command's own stamp does: the tick's wake time
    # on the runner's clock, in us from its start. The smallest arrival-minus-stamp puts that clock on the
    # device's to within the quickest hand-over, which is far below a period.
    start = min(c["t"] - 1000 * c["t_us"] for c in cmds)
    woke = start + 1000 * max(c["t_us"] for c in cmds)
    assert woke < t_kill + LINK_NS, (woke - t_kill) / 1e6
    assert wd["t"] - last_cmd <= 0.1e9 + 2 * T_NS, (wd["t"] - last_cmd) / 1e6  # its timeout, checked each period
    assert wd["applied"] == [0.0, 0.0] and events[-1]["applied"] == [0.0, 0.0]
    header, data = read_log(log)
    assert t_kill - data[-1, 0] <= 0.1e9, (t_kill - data[-1, 0]) / 1e6  # at most 100 ms lost
    res = replay(log)
    assert res["steps"] > 0.8 * RATE and res["mismatches"] == 0
    assert np.isfinite(res["metrics"]["rms_error"]["yaw_rate"])
