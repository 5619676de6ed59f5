"""Real-time loop timing over a pseudo-terminal: ``risefly rig run`` against ``risefly rig emulate``.

For each rate (default 1 kHz and 2 kHz), the emulator and the runner run as separate processes for
``--seconds`` (default 60) with the shipped twin_rotor_rig scenario, and the runner's own numbers are
printed: read -> write latency (from the moment the tick's read returned to the moment its command's
write returned, so it includes the pty write syscall) and wake-up error against the deadline, at
p50 / p99 / p99.9 / max, the share of ticks on time (woke within 10 % of a period; skipped ticks
count as late) and the missed ticks. It also times a raw pty write alone, the part of the latency the
loop does not control, and calibrates the machine: the same deadline loop (sleep, then spin
``SPIN_S`` before the deadline, SCHED_FIFO as the runner asks) with no I/O and no work, in its own
process, at each rate. Its on-time share is the ceiling of any loop of this design on this machine
(on a shared virtual machine the host deschedules the vCPU: a stall of a period or more is a missed
tick however little the loop does), and its stall counts say how often that happens.

    PYTHONPATH=src python3 benchmarks/bench_rig.py [--seconds 60] [--rates 1000,2000] [--backend numba|c]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import tomllib
import tty
from importlib import resources
from pathlib import Path

import tomli_w

CLI = [sys.executable, "-m", "risefly.cli", "rig"]


def pty_write_cost(n: int = 5000) -> dict[str, float]:
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    os.set_blocking(master, False)
    frame = bytes(24)
    ts = []
    for _ in range(n):
        t = time.perf_counter_ns()
        os.write(slave, frame)
        ts.append(time.perf_counter_ns() - t)
        time.sleep(0.0005)
        try:
            os.read(master, 65536)
        except BlockingIOError:
            pass
    os.close(master)
    os.close(slave)
    ts.sort()
    return {q: ts[min(int(f * n), n - 1)] / 1e3 for q, f in (("p50", 0.5), ("p99", 0.99), ("p99.9", 0.999))} | {
        "max": ts[-1] / 1e3
    }


#: The runner's spin window (``RigLoop``'s default ``spin_s``).
SPIN_S = 3e-4

_BARE = """
import os, sys, time
rate, seconds, spin = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
except OSError:
    pass
period = int(round(1e9 / rate)); spin_ns = int(spin * 1e9); tol = period // 10
n = int(seconds * rate); on = missed = 0
deadline = time.perf_counter_ns() + period
for _ in range(n):
    now = time.perf_counter_ns()
    if deadline - now > spin_ns:
        time.sleep((deadline - now - spin_ns) * 1e-9)
    while time.perf_counter_ns() < deadline:
        pass
    late = time.perf_counter_ns() - deadline
    if late >= period:
        missed += late // period
        deadline += (late // period) * period
    elif late <= tol:
        on += 1
    deadline += period
print(on / (n + missed), missed)
"""


def bare_loop(rate: float, seconds: float) -> tuple[float, int]:
    """On-time share and missed ticks of the bare deadline loop (no I/O, no work) at ``rate``."""
    out = subprocess.run([sys.executable, "-c", _BARE, str(rate), str(seconds), str(SPIN_S)], capture_output=True,
                         text=True, check=True).stdout.split()  # fmt: skip
    return float(out[0]), int(out[1])


def scenario(rate: float) -> str:
    """The shipped twin_rotor_rig at ``rate``, measuring rather than stopping: a silent link is 50 periods
    and the overrun budget unlimited (a pty's own jitter reaches several ms on a loaded machine)."""
    with resources.as_file(resources.files("risefly") / "scenarios" / "twin_rotor_rig.toml") as p:
        data = tomllib.loads(Path(p).read_text())
    data["dt"] = 1.0 / rate
    data["rig"].update(rate=rate, silent_ticks=50, max_missed_ticks=10**9)
    fd, path = tempfile.mkstemp(suffix=".toml")
    os.write(fd, tomli_w.dumps(data).encode())
    os.close(fd)
    return path


def one_rate(rate: float, seconds: float, backend: str = "numba") -> dict:
    scen = scenario(rate)
    emu = subprocess.Popen([*CLI, "emulate", scen], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    address = emu.stdout.readline().strip()
    cmd = [*CLI, "run", scen, "--connect", address, "--duration", str(seconds), "--quiet", "--json", "--backend"]
    try:
        res = subprocess.run(
            [*cmd, backend],
            capture_output=True,
            text=True,
            timeout=seconds + 120,
        )
    finally:
        emu.terminate()
        emu.wait()
        os.unlink(scen)
    if res.returncode != 0:
        print(f"{rate:g} Hz: run failed: {res.stderr.strip()}")
    return json.loads(res.stdout)


def fmt(d: dict) -> str:
    return "  ".join(f"{k} {d[k]:8.1f}" for k in ("p50", "p99", "p99.9", "max"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rates", default="1000,2000")
    ap.add_argument("--backend", choices=("numba", "c"), default="numba", help="the runner's controller sample")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} (1 min) at start")
    print(f"raw pty write of a 24-byte frame [us]:   {fmt(pty_write_cost())}")
    for rate in (float(r) for r in args.rates.split(",")):
        share, bare_missed = bare_loop(rate, min(args.seconds, 20.0))
        print(f"{rate:6.0f} Hz, bare deadline loop ({min(args.seconds, 20.0):g} s, no I/O, no work): "
              f"on time {share:.4%}, missed {bare_missed}: the machine's ceiling")  # fmt: skip
        out = one_rate(rate, args.seconds, args.backend)
        tm = out["timing"]
        print(f"{rate:6.0f} Hz, {args.seconds:g} s, {args.backend} ({out['reason']}): {tm['ticks']} ticks, "
              f"missed {tm['missed']}, on time {tm['on_time_share']:.4%}, frames lost {tm['lost']}")  # fmt: skip
        print(f"  read -> write latency [us]:   {fmt(tm['latency_us'])}")
        print(f"  |wake-up - deadline| [us]:    {fmt(tm['period_error_us'])}")
        m = out.get("metrics", {})
        if m:
            print("  rms error: " + ", ".join(f"{k} {v:.4f}" for k, v in m["rms_error"].items()))
    print(f"load average {os.getloadavg()[0]:.2f} (1 min) at the end")


if __name__ == "__main__":
    main()
