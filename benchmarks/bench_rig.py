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
tick however little the loop does), and its stall counts say how often that happens. The run itself
has the emulator recording its events (``--record``) and the runner logging (``--log``, converted to
Parquet at the end): it reports the runner's peak RSS (``VmHWM`` of it and of its children, the
conversion included) and the emulator's own stalls (samples taken over two periods late). More
baselines stand beside the run's read -> write and on-time share: the compiled tick alone after a 1 ms
sleep (no I/O), the same after the runner's wait with its rehearsal (``[rig] rehearse``), and a pty
echo (the same deadline loop reading the frames of a device process and writing the same bytes back,
no work: the link's floor). Each rate is run with the rehearsal and then without (``--rehearse``).

    PYTHONPATH=src python3 benchmarks/bench_rig.py [--seconds 60] [--rates 1000,2000] [--backend numba|c]
        [--rehearse both|on|off]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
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
n = int(seconds * rate); on = missed = worst = 0
deadline = time.perf_counter_ns() + period
for _ in range(n):
    now = time.perf_counter_ns()
    if deadline - now > spin_ns:
        time.sleep((deadline - now - spin_ns) * 1e-9)
    while time.perf_counter_ns() < deadline:
        pass
    late = time.perf_counter_ns() - deadline
    worst = max(worst, late)
    if late >= period:
        missed += late // period
        deadline += (late // period) * period
    elif late <= tol:
        on += 1
    deadline += period
print(on / (n + missed), missed, worst / 1e6)
"""


_ECHO = """
import os, sys, time, tty
rate, seconds, spin = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
period = int(round(1e9 / rate)); spin_ns = int(spin * 1e9); tol = period // 10; n = int(seconds * rate)
master, slave = os.openpty()
tty.setraw(master); tty.setraw(slave)


def wait_until(deadline):
    now = time.perf_counter_ns()
    if deadline - now > spin_ns:
        time.sleep((deadline - now - spin_ns) * 1e-9)
    while time.perf_counter_ns() < deadline:
        pass
    return time.perf_counter_ns() - deadline


if os.fork() == 0:  # the device: a 24-byte frame every period, replies drained
    os.close(slave); os.set_blocking(master, False)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(60))
    except OSError:
        pass
    deadline = time.perf_counter_ns() + period
    for _ in range(n + int(rate)):
        wait_until(deadline)
        os.write(master, bytes(24))
        try:
            os.read(master, 65536)
        except BlockingIOError:
            pass
        deadline += period
    os._exit(0)
os.close(master); os.set_blocking(slave, False)
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
except OSError:
    pass
lat = []; on = missed = 0
deadline = time.perf_counter_ns() + int(1.2 * period)
for _ in range(n):
    late = wait_until(deadline)
    if late >= period:
        missed += late // period
        deadline += (late // period) * period
    elif late <= tol:
        on += 1
    try:
        data = os.read(slave, 65536)
    except BlockingIOError:
        data = b""
    t = time.perf_counter_ns()
    if data:
        os.write(slave, data)
        lat.append(time.perf_counter_ns() - t)
    deadline += period
os.wait()
lat.sort()
print(on / (n + missed), missed, *(lat[min(int(q * len(lat)), len(lat) - 1)] / 1e3 for q in (0.5, 0.99, 0.999)))
"""


def echo_loop(rate: float, seconds: float) -> tuple[float, int, list[float]]:
    """The link's floor: the same deadline loop reading a pty and writing the bytes back (no work), fed by a
    device process at ``rate``; on-time share, missed ticks, read -> write p50/p99/p99.9 [us]."""
    out = subprocess.run([sys.executable, "-c", _ECHO, str(rate), str(seconds), str(SPIN_S)], capture_output=True,
                         text=True, check=True).stdout.split()  # fmt: skip
    return float(out[0]), int(out[1]), [float(v) for v in out[2:]]


def _quantiles(t) -> dict[str, float]:
    import numpy as np

    return {k: float(np.percentile(t, q)) for k, q in (("p50", 50), ("p99", 99), ("p99.9", 99.9))} | {
        "max": float(np.max(t))
    }


def bare_tick(n: int = 3000) -> dict[str, float]:
    """The compiled tick alone (bench_tick.py's), each call after a 1 ms sleep as in a 1 kHz loop [us]."""
    from bench_tick import armed_loop, compiled_tick, frames, timed

    loop = armed_loop()
    return _quantiles(timed(compiled_tick(loop), frames(n, int(loop.rig.arm_after) + 1), 1e-3))


def rehearsed_tick(n: int = 3000) -> dict[str, float]:
    """The compiled tick after the runner's own wait for a deadline 1 ms away [us].

    The wait is :meth:`risefly.rig.loop.RigLoop.wait_until`: a sleep, a spin, and the rehearsal of
    the tick ``REHEARSE_S`` before the deadline."""
    import numpy as np

    from bench_tick import armed_loop, compiled_tick, frames

    loop = armed_loop()
    tick = compiled_tick(loop)
    clock = time.perf_counter_ns
    out, last = np.empty(n), b""
    for k, data in enumerate(frames(n, int(loop.rig.arm_after) + 1)):
        loop.wait_until(clock() + 1_000_000, last)
        t = clock()
        tick(data)
        out[k] = clock() - t
        last = data
    return _quantiles(out * 1e-3)


def bare_loop(rate: float, seconds: float) -> tuple[float, int, float]:
    """On-time share, missed ticks and the longest stall [ms] of the bare deadline loop (no I/O, no work)."""
    out = subprocess.run([sys.executable, "-c", _BARE, str(rate), str(seconds), str(SPIN_S)], capture_output=True,
                         text=True, check=True).stdout.split()  # fmt: skip
    return float(out[0]), int(out[1]), float(out[2])


def scenario(rate: float, rehearse: bool = True) -> str:
    """The shipped twin_rotor_rig at ``rate``, measuring rather than stopping: a silent link is 50 periods
    and the overrun budget unlimited (a pty's own jitter reaches several ms on a loaded machine)."""
    with resources.as_file(resources.files("risefly") / "scenarios" / "twin_rotor_rig.toml") as p:
        data = tomllib.loads(Path(p).read_text())
    data["dt"] = 1.0 / rate
    data["rig"].update(rate=rate, silent_ticks=50, max_missed_ticks=10**9, rehearse=rehearse)
    fd, path = tempfile.mkstemp(suffix=".toml")
    os.write(fd, tomli_w.dumps(data).encode())
    os.close(fd)
    return path


def _status_kb(pid: int) -> dict[str, int]:
    try:
        with open(f"/proc/{pid}/status") as fh:
            return {ln.split(":")[0]: int(ln.split()[1]) for ln in fh if ln.startswith(("VmLck", "VmRSS", "VmHWM"))}
    except OSError:
        return {}


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(p) for p in fh.read().split()]
    except OSError:
        return []


def one_rate(rate: float, seconds: float, backend: str = "numba", rehearse: bool = True) -> dict:
    """One run with the emulator recording (``--record``) and the runner logging (``--log``, converted
    to Parquet at the end); adds ``peak_rss_mb`` (the runner's and its children's VmHWM, conversion
    included), ``locked_rss_mb`` (its largest RSS while memory was locked), ``unlocked_before_exit``
    and the emulator's ``stalls`` (its ``ev="stall"`` events: a sample taken over 2 periods late)."""
    scen = scenario(rate, rehearse)
    tmp = Path(tempfile.mkdtemp(prefix="bench-rig-"))
    rec, log = tmp / "emu.jsonl", tmp / "run.rflog"
    emu = subprocess.Popen([*CLI, "emulate", scen, "--record", str(rec)], stdout=subprocess.PIPE,
                           stderr=subprocess.DEVNULL, text=True)  # fmt: skip
    address = emu.stdout.readline().strip()
    cmd = [*CLI, "run", scen, "--connect", address, "--duration", str(seconds), "--quiet", "--json", "--log", str(log)]
    locked = peak = 0
    unlocked = False
    try:
        with open(tmp / "out", "w+") as out, open(tmp / "err", "w+") as err:
            proc = subprocess.Popen([*cmd, "--backend", backend], stdout=out, stderr=err)
            end = time.monotonic() + seconds + 120
            while True:
                pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
                if pid or time.monotonic() > end:
                    break
                st = _status_kb(proc.pid)
                if st.get("VmLck", 0) > 0:
                    locked = max(locked, st["VmRSS"])
                elif locked and "VmLck" in st:
                    unlocked = True
                # VmHWM of the runner and its conversion child, not ru_maxrss: a forked child inherits the
                # high-water mark of this (large) benchmark process before its exec
                peak = max(peak, st.get("VmHWM", 0), *(_status_kb(c).get("VmHWM", 0) for c in _children(proc.pid)))
                time.sleep(0.05)
            if not pid:
                proc.kill()
                _, status, usage = os.wait4(proc.pid, 0)
            proc.returncode = os.waitstatus_to_exitcode(status)
            out.seek(0)
            err.seek(0)
            stdout, stderr = out.read(), err.read()
    finally:
        emu.terminate()
        emu.wait()
        os.unlink(scen)
    events = [json.loads(line) for line in rec.read_text().splitlines() if line.strip()]
    shutil.rmtree(tmp)
    if proc.returncode != 0:
        print(f"{rate:g} Hz: run failed: {stderr.strip()}")
    res = json.loads(stdout)
    stalls = [e["late_ns"] for e in events if e["ev"] == "stall"]
    res["peak_rss_mb"] = peak / 1024
    res["locked_rss_mb"] = locked / 1024
    res["unlocked_before_exit"] = unlocked
    res["stalls"] = {"count": len(stalls), "max_ms": max(stalls, default=0) / 1e6, "events": len(events)}
    return res


def fmt(d: dict) -> str:
    return "  ".join(f"{k} {d[k]:8.1f}" for k in ("p50", "p99", "p99.9", "max"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rates", default="1000,2000")
    ap.add_argument("--backend", choices=("numba", "c"), default="numba", help="the runner's controller sample")
    ap.add_argument("--rehearse", choices=("on", "off", "both"), default="both",
                    help="[rig] rehearse of the runs (both: one run with, then one without, per rate)")  # fmt: skip
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} (1 min) at start")
    print(f"raw pty write of a 24-byte frame [us]:   {fmt(pty_write_cost())}")
    print(f"bare compiled tick after a 1 ms sleep [us]: {fmt(bare_tick())}")
    print(f"the same after the runner's wait, rehearsed [us]: {fmt(rehearsed_tick())}")
    modes = {"on": (True,), "off": (False,), "both": (True, False)}[args.rehearse]
    for rate in (float(r) for r in args.rates.split(",")):
        share, bare_missed, worst = bare_loop(rate, min(args.seconds, 20.0))
        print(f"{rate:6.0f} Hz, bare deadline loop ({min(args.seconds, 20.0):g} s, no I/O, no work): on time "
              f"{share:.4%}, missed {bare_missed}, longest stall {worst:.2f} ms: the machine's ceiling")  # fmt: skip
        share, echo_missed, echo = echo_loop(rate, min(args.seconds, 20.0))
        print(f"{rate:6.0f} Hz, pty echo ({min(args.seconds, 20.0):g} s, read then write the same bytes, no work): "
              f"on time {share:.4%}, missed {echo_missed}, read -> write p50 {echo[0]:.1f}  p99 {echo[1]:.1f}  "
              f"p99.9 {echo[2]:.1f} us: the link's floor")  # fmt: skip
        for rehearse in modes:
            out = one_rate(rate, args.seconds, args.backend, rehearse)
            tm = out["timing"]
            print(f"{rate:6.0f} Hz, {args.seconds:g} s, {args.backend}, rehearse {'on' if rehearse else 'off'} "
                  f"({out['reason']}): {tm['ticks']} ticks, missed {tm['missed']}, on time {tm['on_time_share']:.4%}, "
                  f"frames lost {tm['lost']}")  # fmt: skip
            print(f"  read -> write latency [us]:   {fmt(tm['latency_us'])}")
            print(f"  |wake-up - deadline| [us]:    {fmt(tm['period_error_us'])}")
            st = out["stalls"]
            print(f"  runner peak RSS {out['peak_rss_mb']:.0f} MB (log conversion included; {out['locked_rss_mb']:.0f} "
                  f"MB while locked, unlocked before exit: {out['unlocked_before_exit']}); emulator --record: "
                  f"{st['events']} events, {st['count']} stalls (max {st['max_ms']:.1f} ms late)")  # fmt: skip
            m = out.get("metrics", {})
            if m:
                print("  rms error: " + ", ".join(f"{k} {v:.4f}" for k, v in m["rms_error"].items()))
    print(f"load average {os.getloadavg()[0]:.2f} (1 min) at the end")


if __name__ == "__main__":
    main()
