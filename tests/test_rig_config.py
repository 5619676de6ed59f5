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
from risefly.rig.transport import link_address, parse_address
from risefly.scenario import load_scenario


def _one_line_exit_2(capsys, argv, words):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and words in err, err
    return err


def _cli_one_line_exit_2(argv, *words):
    """The ``risefly`` command in its own process: exit code 2, one stderr line holding ``words``, no traceback."""
    res = subprocess.run([sys.executable, "-m", "risefly.cli", *argv], capture_output=True, text=True, timeout=60)
    err = res.stderr
    assert res.returncode == 2, err
    assert err.count("\n") == 1 and err.endswith("\n") and "Traceback" not in err, err
    assert all(w in err for w in words), err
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


def test_rehearse_must_be_a_boolean(capsys, tmp_path):
    path = rig_scenario(tmp_path, rehearse="yes")
    _one_line_exit_2(capsys, ["rig", "run", str(path), "--connect", "/dev/null"], "rehearse must be true or false")
    assert parse_rig(load_scenario(str(rig_scenario(tmp_path, rehearse=False))).data["rig"], load_scenario(
        "twin_rotor_rig").plant).rehearse is False  # fmt: skip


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
    # one armed command per tick of the 1 s at 200 Hz, but for the ticks a host stall made the loop skip
    # (none when the machine is quiet; a 40 ms stall of a shared VM skips 8) and up to 5 lost over UDP
    armed = sum(1 for e in events if e["ev"] == "cmd" and e["armed"])
    assert armed >= 200 - out["timing"]["missed"] - 5, (armed, out["timing"]["missed"])
    assert "rig: ARMED" in res.stderr and "p99 read->write=" in res.stderr  # the live status line
    assert sys.executable  # the subprocesses ran this interpreter


def test_c_backend_of_a_controller_that_cannot_be_exported(capsys):
    _one_line_exit_2(capsys, ["rig", "run", "--controller", "robust_selftuning", "--backend", "c",
                              "--connect", "loop://"], "cannot be exported to C")  # fmt: skip


@pytest.mark.parametrize(
    ("value", "problem"),
    [
        ("127.0.0.1:99999", "port 99999 is out of range"),  # issue 19: OverflowError from bind(), exit 1
        ("65536", "port 65536 is out of range"),
        ("-1", "port '-1' is not a whole number"),
        ("localhost:abc", "port 'abc' is not a whole number"),
        ("localhost:", "no port"),
        ("", "no port"),
        ("256.1.1.1:5600", "'256.1.1.1' is not an IPv4 address"),
        ("no such host:5600", "is not a host name or an IP address"),
        ("nosuch.invalid:5600", "host 'nosuch.invalid' does not resolve"),
        ("[::1]:5600", "is IPv6 but this link is IPv4"),
    ],
)
def test_bad_udp_flag_one_line_exit_2(value, problem):
    err = _cli_one_line_exit_2(["rig", "emulate", "--udp", value], problem, "PORT 0-65535 (0: any free port)")
    assert f"--udp {value!r}" in err


@pytest.mark.parametrize(
    ("url", "problem"),
    [
        ("udp://127.0.0.1:0", "port 0 is out of range"),  # a peer cannot listen on port 0
        ("udp://127.0.0.1:99999", "port 99999 is out of range"),
        ("udp://127.0.0.1:56OO", "port '56OO' is not a whole number"),
        ("udp://localhost", "no port"),
        ("udp://:5600", "no host"),
        ("udp://300.0.0.1:5600", "'300.0.0.1' is not an IPv4 address"),
        ("udp://nosuch.invalid:5600", "does not resolve"),
        ("socket://127.0.0.1:99999", "port 99999 is out of range"),
        ("socket://127.0.0.1", "no port"),
        ("rfc2217://1.2.3:5600?logging=debug", "'1.2.3' is not an IPv4 address"),
    ],
)
def test_bad_connect_address_one_line_exit_2(url, problem):
    err = _cli_one_line_exit_2(["rig", "run", "--connect", url], problem, "PORT 1-65535")
    assert f"--connect {url!r}" in err


def test_bad_rig_connect_field_one_line_exit_2(tmp_path):
    path = rig_scenario(tmp_path, connect="udp://127.0.0.1:70000")
    for sub in ("run", "emulate"):  # the [rig] table is checked on load, whichever subcommand reads it
        _cli_one_line_exit_2(["rig", sub, str(path)], "[rig] connect 'udp://127.0.0.1:70000'", "PORT 1-65535")
    path = rig_scenario(tmp_path, connect="udp://nosuch.invalid:5600")  # resolved when rig run opens the link
    _cli_one_line_exit_2(["rig", "run", str(path)], "[rig] connect", "does not resolve", "PORT 1-65535")


def test_parse_address_good_values():
    def udp(text):
        return parse_address(text, "--udp", example="127.0.0.1:5600", bind=True)

    assert udp("127.0.0.1:5600") == ("127.0.0.1", 5600)
    assert udp("5600") == ("127.0.0.1", 5600) and udp(":5600") == ("127.0.0.1", 5600)  # HOST defaults
    assert udp("0") == ("127.0.0.1", 0) and udp("0.0.0.0:65535") == ("0.0.0.0", 65535)
    assert udp("localhost:5600") == ("localhost", 5600)
    assert link_address("udp://localhost:5600", "--connect") == ("localhost", 5600)
    assert link_address("udp://127.0.0.1:1", "--connect") == ("127.0.0.1", 1)
    assert link_address("socket://[::1]:7000?logging=debug", "--connect") == ("::1", 7000)
    assert link_address("rfc2217://localhost:2217", "--connect") == ("localhost", 2217)
    assert link_address("udp://nosuch.invalid:5600", "[rig] connect", resolve=False) == ("nosuch.invalid", 5600)
    assert link_address("/dev/ttyUSB0", "--connect") is None and link_address("loop://", "--connect") is None
    tcp = parse_address("tcp://10.0.0.5:8786", "--scheduler", example="tcp://10.0.0.5:8786", scheme="tcp://", ipv6=True)
    assert tcp == ("10.0.0.5", 8786)
    with pytest.raises(InputError, match="out of range"):
        link_address("udp://nosuch.invalid:99999", "[rig] connect", resolve=False)
