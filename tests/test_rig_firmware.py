"""The reference device loop in examples/rig_firmware.c, built with the real C compiler and checked
against risefly's own encoder and decoder (host build: stdin/stdout stand in for the UART)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from risefly.rig.protocol import COMMAND, FLAG_ARMED, FLAG_DEVICE_ARMED, FLAG_WATCHDOG, Decoder, encode

SRC = Path(__file__).resolve().parents[1] / "examples" / "rig_firmware.c"


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_firmware_speaks_the_protocol(tmp_path):
    exe = tmp_path / "fw"
    subprocess.run(["cc", "-O2", "-Wall", "-Wextra", "-Werror", "-DRISEFLY_HOST_TEST", str(SRC), "-o", str(exe)],
                   check=True)  # fmt: skip
    bad = bytearray(encode(COMMAND, 2, 0, [9.0, 9.0], FLAG_ARMED))
    bad[16] ^= 0x04  # one flipped bit: the device must not act on it
    cmds = encode(COMMAND, 1, 0, [3.5, -30.0], FLAG_ARMED) + bytes(bad)
    res = subprocess.run([str(exe), "long"], input=cmds, capture_output=True, timeout=30, check=True)
    dec = Decoder()
    frames = dec.feed(res.stdout)
    assert [f.seq for f in frames] == list(range(200)) and dec.stats.bad == 0
    assert [f.t_us for f in frames[:3]] == [0, 2000, 4000]
    applied = [tuple(float(v) for v in line.split()[2:]) for line in res.stderr.decode().splitlines()]
    assert applied == [(0.0, 0.0), (3.5, -24.0), (0.0, 0.0)]  # safe first; clipped to +-24 V; watchdog
    assert frames[0].flags == 0 and frames[1].flags == FLAG_DEVICE_ARMED
    assert frames[1].values == (1.75, -11.0)  # sensors echo the applied command in the host build
    t_trip = next(f.t_us for f in frames if f.flags & FLAG_WATCHDOG)
    assert 100_000 < t_trip <= 104_000  # 100 ms after the last command, latched from then on
    assert all(f.flags == FLAG_WATCHDOG for f in frames if f.t_us >= t_trip)
