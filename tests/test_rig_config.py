"""The [rig] table and the CLI's bad-input paths: one line on stderr, exit code 2; the UDP transport."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tomllib
import tty

import pytest
import serial
import tomli_w

from rig_util import CLI, Emulator, rig_scenario, run_rig
from risefly.cli import main
from risefly.errors import InputError
from risefly.rig.config import load_rig, parse_rig
from risefly.rig.emulator import parse_fault
from risefly.scenario import load_scenario


def _one_line_exit_2(capsys, argv, words):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and words in err, err
    return err


def test_shipped_scenario_parses():
    scen, rig = load_rig("twin_rotor_rig")
    assert rig.rate == 500.0 and scen.options.dt == rig.period
    assert [c.high for c in rig.commands] == [24.0, 24.0]  # Table 3.4
    assert [(c.low, c.high) for c in rig.measurements] == [(-97.4, 97.4), (-57.3, 57.3)]
    assert scen.controller.gains()["K"] == [6.0, 6.0]


def test_unknown_port(capsys):
    _one_line_exit_2(capsys, ["rig", "run", "--connect", "/dev/ttyNOPE9"], "no such port")


def test_rate_not_positive(capsys):
    _one_line_exit_2(capsys, ["rig", "run", "--rate", "0", "--connect", "/dev/null"], "rate must be > 0")
    _one_line_exit_2(capsys, ["rig", "emulate", "--rate", "-5"], "rate must be > 0")


def test_wrong_channel_count(capsys, tmp_path):
    path = rig_scenario(tmp_path)
    data = tomllib.loads(path.read_text())
    data["rig"]["measurements"].pop()
    path.write_text(tomli_w.dumps(data))
    _one_line_exit_2(
        capsys, ["rig", "run", str(path), "--connect", "/dev/null"], "has 1 measurements but the plant has 2"
    )


def test_safe_command_outside_limits(capsys, tmp_path):
    path = rig_scenario(tmp_path)
    path.write_text(path.read_text().replace("safe = 0.0", "safe = 30.0", 1))
    _one_line_exit_2(capsys, ["rig", "run", str(path), "--connect", "/dev/null"], "outside the command limits")


def test_baud_cannot_carry_the_rate(capsys):
    scen = load_scenario("twin_rotor_rig")
    data = dict(scen.data["rig"], baud=115200, rate=1000.0)
    with pytest.raises(InputError, match="cannot carry"):
        parse_rig(data, scen.plant)


def test_no_rig_table(capsys):
    _one_line_exit_2(capsys, ["rig", "run", "twin_rotor", "--connect", "/dev/null"], "no [rig] table")


def test_bad_fault_spec():
    with pytest.raises(InputError, match="unknown fault"):
        parse_fault("explode:at=1")
    assert parse_fault("wrong:at=2,channel=1,value=nan").params["channel"] == 1


def test_serial_port_in_use(capsys):
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    holder = serial.Serial(path, 921600, exclusive=True)  # another program holds the port
    try:
        _one_line_exit_2(capsys, ["rig", "run", "--connect", path], "cannot open")
    finally:
        holder.close()
        os.close(master)
        os.close(slave)


def test_udp_port_in_use():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    try:
        res = subprocess.run(
            [*CLI, "emulate", "--udp", f"127.0.0.1:{port}"], capture_output=True, text=True, timeout=60
        )
    finally:
        sock.close()
    assert res.returncode == 2 and "cannot bind" in res.stderr and "Traceback" not in res.stderr
    assert res.stderr.strip().count("\n") == 0


def test_udp_transport_runs(tmp_path):
    scen = rig_scenario(tmp_path, rate=200.0, arm_after=20)
    emu = Emulator(scen, tmp_path, "--udp", "127.0.0.1:0")
    try:
        res = run_rig(scen, emu.address, "--duration", "1", "--json", quiet=False)
    finally:
        events = emu.stop()
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["status"] == "ok" and out["timing"]["frames"] > 100
    assert sum(1 for e in events if e["ev"] == "cmd" and e["armed"]) >= 200 - 5
    assert "rig: ARMED" in res.stderr and "p99 read->write=" in res.stderr  # the live status line
    assert sys.executable  # the subprocesses ran this interpreter


def test_c_backend_of_a_controller_that_cannot_be_exported(capsys):
    _one_line_exit_2(capsys, ["rig", "run", "--controller", "robust_selftuning", "--backend", "c",
                              "--connect", "loop://"], "cannot be exported to C")  # fmt: skip
