"""Helpers of the rig tests: scenario files, the emulator and the runner as real subprocesses."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

CLI = [sys.executable, "-m", "risefly.cli", "rig"]


def rig_scenario(tmp: Path, name: str = "rig.toml", **rig: Any) -> Path:
    """The shipped twin_rotor_rig scenario with ``[rig]`` fields replaced (``controller=`` too)."""
    with resources.as_file(resources.files("risefly") / "scenarios" / "twin_rotor_rig.toml") as p:
        data = tomllib.loads(Path(p).read_text())
    ctrl = rig.pop("controller", None)
    if ctrl:
        data["controller"].update(ctrl)
    emu = rig.pop("emulator", None)
    if emu:
        data["rig"]["emulator"].update(emu)
    meas = rig.pop("measurements", None)
    if meas:
        for ch, upd in zip(data["rig"]["measurements"], meas, strict=True):
            ch.update(upd)
    data["rig"].update(rig)
    if "rate" in rig:
        data["dt"] = 1.0 / rig["rate"]
    path = tmp / name
    path.write_text(tomli_w.dumps(data))
    return path


class Emulator:
    """``risefly rig emulate`` in a subprocess, recording its events."""

    def __init__(self, scenario: Path | str, tmp: Path, *args: str) -> None:
        self.record = tmp / f"emu-{time.monotonic_ns()}.jsonl"
        self.proc = subprocess.Popen(
            [*CLI, "emulate", str(scenario), "--record", str(self.record), *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.address = self.proc.stdout.readline().strip()
        assert self.address, self.proc.stderr.read()

    def stop(self) -> list[dict[str, Any]]:
        """SIGTERM, wait, and return the recorded events."""
        if self.proc.poll() is None:
            self.proc.terminate()
        self.proc.wait(timeout=20)
        return self.events()

    def events(self) -> list[dict[str, Any]]:
        """Events recorded so far."""
        if not self.record.exists():
            return []
        out = []
        for line in self.record.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                break  # a line being written
        return out


def run_rig(
    scenario: Path | str, address: str, *args: str, timeout: float = 120, quiet: bool = True
) -> subprocess.CompletedProcess:
    """``risefly rig run`` to completion."""
    return subprocess.run(
        [*CLI, "run", str(scenario), "--connect", address, *(["--quiet"] if quiet else []), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def start_rig(scenario: Path | str, address: str, *args: str) -> subprocess.Popen:
    """``risefly rig run`` in the background."""
    return subprocess.Popen(
        [*CLI, "run", str(scenario), "--connect", address, "--quiet", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_armed(emu: Emulator, timeout: float = 30.0, after_s: float = 0.0) -> int:
    """Block until the emulator has received ARMED commands for ``after_s``; returns the arming time [ns]."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        armed = [e["t"] for e in emu.events() if e["ev"] == "cmd" and e["armed"]]
        if armed and time.monotonic_ns() - armed[0] >= after_s * 1e9:
            return armed[0]
        time.sleep(0.02)
    raise AssertionError("the runner never armed")


def commands(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Command events, in arrival order."""
    return [e for e in events if e["ev"] == "cmd"]


def first_safe_after(events: list[dict[str, Any]], t_ns: float) -> dict[str, Any]:
    """The first command received after ``t_ns`` that is disarmed; asserts every later one is too."""
    after = [c for c in commands(events) if c["t"] > t_ns]
    safe = [i for i, c in enumerate(after) if not c["armed"]]
    assert safe, "no safe command after the fault"
    rest = after[safe[0] :]
    assert all(not c["armed"] and c["applied"] == [0.0, 0.0] for c in rest), "an armed command after the safe one"
    return after[safe[0]]


def one_line_reason(stderr: str) -> str:
    """The runner's last stderr line, checking no traceback came with it."""
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith("risefly rig: warning")]
    return lines[-1]
