"""The real-time loop of ``risefly rig run``: read -> update -> write at a fixed rate, safely.

Timing: deadline-based (next deadline = previous + period, so no drift), a sleep to
``spin_s`` before the deadline then a busy-wait on ``time.perf_counter_ns``; the first deadline is
aligned to the arrival of the device's frames (``align`` periods after one). A tick that wakes a
whole period late skips the missed ticks (counted; the controller and reference model catch up with
the last measurement held), and the run stops safely once ``max_missed_ticks`` are spent (the
overrun policy of ros2_control and Simulink Desktop Real-Time). Garbage collection is frozen and
disabled while the loop runs; SCHED_FIFO, CPU affinity and locked memory are requested when asked
for (a warning, not a failure, when not permitted).

States: DISARMED (reading, sending the safe command with ARMED = 0) -> ARMED after ``arm_after``
valid frames in a row (controller reset, t = 0) -> FAULT (latched). Every fault sends the safe
command at the tick that detects it and keeps sending it for ``stop_hold`` seconds; the run then
ends with a one-line reason (exit 1). Faults: no valid frame for ``silent_ticks`` periods,
``max_bad_frames`` bad frames in a row, a measurement non-finite or outside its range, a non-finite
controller output, the overrun budget spent, the device's watchdog reported, the link closed, the
log failing (a full disk), SIGINT/SIGTERM.

The controller is the scenario's, stepped through :func:`risefly.fdm.sample.flight_sample`: the
same compiled kernel as the simulations, the exact ZOH step of the reference model (3.1), the
command clipped to the ``[rig]`` limits with the robust family's anti-windup, then rate-limited.
"""

from __future__ import annotations

import ctypes
import gc
import math
import os
import signal
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import expm

from risefly.rig import protocol as proto
from risefly.rig.config import RigConfig
from risefly.rig.log import F_CATCHUP, F_NEW, F_STEPPED, LogWriter, columns
from risefly.rig.transport import Link

DISARMED, ARMED, FAULT = 0, 1, 2


@dataclass
class RunResult:
    """Outcome of a run.

    Attributes
    ----------
    code : int
        0 clean stop, 1 fault or signal.
    reason : str
        One line.
    stats : dict
        Counters and timing percentiles.
    """

    code: int
    reason: str
    stats: dict[str, Any] = field(default_factory=dict)


def realtime_setup(priority: int | None, cpu: int | None, lock: bool) -> list[str]:
    """Ask for SCHED_FIFO, CPU affinity and locked memory; returns warnings for what was refused."""
    notes = []
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, ValueError) as exc:
            notes.append(f"CPU affinity {cpu} refused ({exc}); running unpinned")
    if priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            notes.append(
                f"SCHED_FIFO {priority} refused ({getattr(exc, 'strerror', exc)}); running at normal priority "
                "(grant rtprio in /etc/security/limits.conf, or setcap cap_sys_nice, or run as root)"
            )
    if lock:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(3) != 0:  # MCL_CURRENT | MCL_FUTURE
            notes.append(f"mlockall refused ({os.strerror(ctypes.get_errno())}); memory may be paged (raise memlock)")
    return notes


class RigLoop:
    """One run of a scenario's controller against a rig.

    Parameters
    ----------
    scenario : Scenario
    rig : RigConfig
    link : Link
    log_path : str, optional
        Crash-safe log (see :mod:`risefly.rig.log`).
    lockstep : bool
        Answer each frame as it comes (the device runs in lockstep); no deadlines.
    status : bool
        Live status line on stderr.
    spin_s : float
        Busy-wait before each deadline [s].
    """

    def __init__(
        self,
        scenario: Any,
        rig: RigConfig,
        link: Link,
        log_path: str | None = None,
        lockstep: bool = False,
        status: bool = True,
        spin_s: float = 3e-4,
    ) -> None:
        from risefly.controllers.dispatch import kind_tag
        from risefly.fdm.sample import anti_windup_fields

        self.scen, self.rig, self.link = scenario, rig, link
        self.lockstep, self.status = lockstep, status
        self.spin_ns = int(spin_s * 1e9)
        plant, ref, ctrl = scenario.plant, scenario.reference, scenario.controller
        self.m, n = plant.m, ref.n
        self.dt = rig.period
        self.meas_pos, self.cmd_pos = rig.in_plant_order(plant)
        self.ctrl = ctrl
        self.tag = kind_tag(ctrl.kind)
        self.params = ctrl.params()
        q = ref.B_m.shape[1]
        M = np.zeros((n + q, n + q))
        M[:n, :n], M[:n, n:] = ref.A_m, ref.B_m
        E = expm(M * self.dt)
        self.Ad, self.Bd = np.ascontiguousarray(E[:n, :n]), np.ascontiguousarray(E[:n, n:])
        self.Am, self.Bm = np.ascontiguousarray(ref.A_m), np.ascontiguousarray(ref.B_m)
        self.C = np.ascontiguousarray(plant.C)
        self.reference = ref
        self.reads_ref = bool(ctrl.reads & {"x_m", "x"})
        self.anti_windup = anti_windup_fields(ctrl)  # by field name, as in flight (fdm.sample)
        self.saved = np.zeros(2 * ctrl.m)
        cmds = [rig.commands[j] for j in self.cmd_pos]
        meas = [rig.measurements[j] for j in self.meas_pos]
        self.limits = np.array([c.high for c in cmds])
        self.rate_dt = np.array([c.rate_limit * self.dt for c in cmds])
        self.safe_plant = np.array([c.safe for c in cmds])
        self.safe_raw = tuple((c.safe - c.offset) / c.scale for c in rig.commands)
        self.m_scale = [c.scale for c in meas]
        self.m_off = [c.offset for c in meas]
        self.m_low = [c.low for c in meas]
        self.m_high = [c.high for c in meas]
        self.c_scale = [c.scale for c in rig.commands]
        self.c_off = [c.offset for c in rig.commands]
        self.header = {
            "format": "risefly rig log 1",
            "scenario": _jsonable(scenario.data),
            "scenario_name": scenario.name,
            "controller": ctrl.name,
            "gains": _jsonable(ctrl.gains()),
            "rate": rig.rate,
            "outputs": list(plant.outputs),
            "inputs": list(plant.inputs),
            "output_units": list(plant.output_units),
            "input_units": list(plant.input_units),
            "lockstep": lockstep,
            "columns": list(columns(plant.outputs, plant.inputs)),
        }
        self.width = len(self.header["columns"])
        self.log = LogWriter(log_path, self.header, self.width) if log_path else None
        self._stop_signal: str | None = None

    # -- controller -------------------------------------------------------------------------------
    def _reset_controller(self, horizon_s: float) -> None:
        self.state = self.ctrl.initial_state()
        n = self.reference.n
        self.xm = self.reference.x_m0.copy()
        steps = int(math.ceil(horizon_s / self.dt)) + 2
        self.um = np.ascontiguousarray(self.reference.sample_inputs(np.arange(steps) * self.dt))
        self.um_rows = list(self.um)  # row views made once, not in the loop
        self.k_ctrl = 0
        self.refbuf = np.zeros(3 * n) if self.reads_ref else np.empty(0)
        self.xv = np.zeros(self.scen.plant.n)

    def _step_controller(self, y: np.ndarray) -> None:
        """One controller sample at t = k dt (fills u_cmd, u_app, y_m)."""
        from risefly.fdm.sample import flight_sample

        rows = self.um_rows
        k = min(self.k_ctrl, len(rows) - 1)
        flight_sample(
            self.tag, self.params, self.state, k * self.dt, self.dt, y, self.xm, rows[k],
            rows[k - 1] if k else rows[0], self.Am, self.Bm, self.C, self.Ad, self.Bd,
            self.refbuf, self.refbuf, self.limits, self.anti_windup, self.u_cmd, self.u_sat, self.ym,
            self.e, self.scratch, self.saved,
        )  # fmt: skip
        self.k_ctrl += 1

    # -- the loop -----------------------------------------------------------------------------------
    @property
    def stopped_by(self) -> str | None:
        """The signal that stopped the last run ("SIGINT", "SIGTERM"), or None."""
        return self._stop_signal or None

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self._stop_signal = signal.Signals(signum).name

    def run(self, duration: float) -> RunResult:  # noqa: C901 (one loop, one state machine)
        """Run until ``duration`` [s] after arming, a fault or a signal; always ends commanding safe."""
        rig = self.rig
        m = self.m
        self.u_cmd, self.u_sat, self.ym, self.e = np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m)
        self.scratch = np.zeros(self.reference.n)
        self._reset_controller(1.0)
        self._step_controller(np.zeros(m))  # compile (or load from numba's cache) before the first tick
        self._reset_controller(duration + 1.0)
        y = np.zeros(m)
        u_out = self.safe_plant.copy()
        u_prev = self.safe_plant.copy()
        wire_u = list(self.safe_raw)
        row = np.zeros(self.width)
        iy, iym, iu, iuc = 12, 12 + m, 12 + 2 * m, 12 + 3 * m
        dec = proto.Decoder(kind=proto.MEASUREMENT, n_values=len(rig.measurements))
        fsize = proto.frame_size(len(rig.measurements))
        main = threading.current_thread() is threading.main_thread()  # handlers only work there
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
        period = int(round(self.dt * 1e9))
        lat: list[int] = []
        perr: list[int] = []
        state, reason, code = DISARMED, "", 0
        good = silent = garbage_mark = 0
        seq_used, t_dev = -1, -1
        cmd_seq = 1  # 0 is the hello frame's (a repeated 0 is a duplicate to the device's decoder)
        tick = arm_tick = 0
        missed = 0
        stop_at: int | None = None
        last_status = 0
        first_frame: proto.Frame | None = None

        def fault(why: str, now: int) -> None:
            nonlocal state, reason, code, stop_at
            if state != FAULT:
                state, reason, code = FAULT, why, 1
                stop_at = now + int(rig.stop_hold * 1e9)

        gc.collect()  # tens of ms with numba loaded: before the first deadline, not after
        gc.freeze()
        gc.disable()
        # wait for the device's stream, then align the ticks to it
        t_start = time.perf_counter_ns()
        hello = proto.encode(proto.COMMAND, 0, 0, self.safe_raw, 0)
        while first_frame is None:
            self.link.write(hello)  # a UDP device learns the host's address from it
            if self.link.wait(0.1):
                frames = dec.feed(self.link.read())
                if frames:
                    first_frame = frames[-1]
            if self._stop_signal or time.perf_counter_ns() - t_start > 3e9:
                gc.enable()
                gc.unfreeze()
                for s, h in old.items():
                    signal.signal(s, h)
                why = f"stopped by {self._stop_signal}" if self._stop_signal else "no valid frame within 3 s"
                return RunResult(1, f"{why} from {self.link.description} (device running? right baud and channels?)")
        t0 = time.perf_counter_ns()
        deadline = t0 + int(rig.align * period) if not self.lockstep else t0
        pending = [first_frame]
        garbage_mark = dec.stats.garbage_bytes
        try:
            while True:
                # ---- wait for the deadline: sleep, then spin
                if not self.lockstep:
                    now = time.perf_counter_ns()
                    if deadline - now > self.spin_ns:
                        time.sleep((deadline - now - self.spin_ns) * 1e-9)
                    while time.perf_counter_ns() < deadline:
                        pass
                    wake = time.perf_counter_ns()
                    late = (wake - deadline) // period
                else:  # lockstep: answer each frame as it comes
                    if not pending and not self.link.wait(max(rig.silent_ticks * self.dt, 1.0)):
                        silent = rig.silent_ticks - 1
                    wake = time.perf_counter_ns()
                    late = 0
                    deadline = wake
                catchup = 0
                if late > 0:
                    missed += late
                    deadline += late * period
                    tick += late
                    catchup = late
                # ---- read
                try:
                    data = self.link.read()
                except ConnectionError as exc:
                    data = b""
                    fault(f"link lost: {exc}", wake)
                t_read = time.perf_counter_ns()
                frames = pending + dec.feed(data) if pending else dec.feed(data)
                pending = []
                flags = 0
                if frames:
                    f = frames[-1]
                    silent = 0
                    garbage_mark = dec.stats.garbage_bytes
                    seq_used, t_dev = f.seq, f.t_us
                    flags |= F_NEW
                    ok = True
                    for i in range(m):
                        v = self.m_scale[i] * f.values[self.meas_pos[i]] + self.m_off[i]
                        y[i] = v
                        if not (self.m_low[i] <= v <= self.m_high[i] and math.isfinite(v)):
                            ok = False
                            bad_i = i
                    if not ok:
                        name = self.scen.plant.outputs[bad_i]
                        unit = self.scen.plant.output_units[bad_i]
                        if state == ARMED:
                            fault(
                                f"measurement {name} = {y[bad_i]:g} {unit} outside its range "
                                f"[{self.m_low[bad_i]:g}, {self.m_high[bad_i]:g}] (seq {f.seq})",
                                wake,
                            )
                        good = 0
                    elif state == DISARMED:
                        good += 1  # ticks with a fresh valid frame: a burst of buffered frames is one

                    if state == ARMED and f.flags & proto.FLAG_WATCHDOG:
                        fault("the device's watchdog fired (commands arrived too late): outputs at safe", wake)
                else:
                    silent += 1
                bad_run = dec.bad_in_row + (dec.stats.garbage_bytes - garbage_mark) // fsize
                if bad_run >= rig.max_bad_frames:
                    fault(f"{bad_run} bad frames in a row (bad CRC, bad header or garbage) from the device", wake)
                if silent >= rig.silent_ticks:
                    fault(f"no valid frame for {silent} periods ({silent * self.dt * 1e3:.1f} ms): link silent", wake)
                if missed > rig.max_missed_ticks:
                    fault(
                        f"overrun budget spent: {missed} ticks missed (max_missed_ticks = {rig.max_missed_ticks})", wake
                    )
                if self._stop_signal:
                    fault(f"stopped by {self._stop_signal}", wake)
                if self.log is not None and self.log.error:
                    fault(self.log.error, wake)
                # ---- update
                if state == DISARMED and good >= rig.arm_after:
                    state, arm_tick = ARMED, tick
                    self.k_ctrl = 0
                    catchup = 0
                if state == ARMED:
                    for _ in range(catchup):  # skipped ticks: hold the last measurement
                        self._step_controller(y)
                        self._log(row, tick, wake, t0, t_dev, seq_used, state, F_STEPPED | F_CATCHUP, missed, dec,
                                  0, 0, y, iy, iym, iu, iuc, u_out)  # fmt: skip
                    self._step_controller(y)
                    flags |= F_STEPPED
                    finite = True
                    for i in range(m):
                        c = self.u_sat[i]
                        if not math.isfinite(self.u_cmd[i]):
                            finite = False
                        r = self.rate_dt[i]
                        lo, hi = u_prev[i] - r, u_prev[i] + r
                        u_out[i] = lo if c < lo else hi if c > hi else c
                    if not finite:
                        fault(f"controller output non-finite at t = {(tick - arm_tick) * self.dt:.3f} s", wake)
                    if tick - arm_tick >= int(round(duration / self.dt)) and state == ARMED:
                        state, reason, stop_at = FAULT, "done", wake + int(rig.stop_hold * 1e9)
                        code = 0
                if state != ARMED:
                    for i in range(m):
                        u_out[i] = self.safe_plant[i]
                    if not flags & F_STEPPED:  # a stepped tick keeps the controller's command in the log
                        self.u_cmd[:] = self.safe_plant
                # ---- write
                for i in range(m):
                    u_prev[i] = u_out[i]
                    j = self.cmd_pos[i]
                    wire_u[j] = (u_out[i] - self.c_off[j]) / self.c_scale[j]
                frame = proto.encode(
                    proto.COMMAND, cmd_seq, (wake - t0) // 1000, wire_u, proto.FLAG_ARMED if state == ARMED else 0
                )
                try:
                    self.link.write(frame)
                except ConnectionError as exc:
                    fault(f"link lost: {exc}", wake)
                t_write = time.perf_counter_ns()
                cmd_seq += 1
                latency = t_write - t_read
                if frames and len(lat) < 1 << 22:
                    lat.append(latency)
                if not self.lockstep and len(perr) < 1 << 22:
                    perr.append(wake - deadline)
                self._log(row, tick, wake, t0, t_dev, seq_used, state, flags, missed, dec, latency,
                          wake - deadline if not self.lockstep else 0, y, iy, iym, iu, iuc, u_out)  # fmt: skip
                # ---- status, stop
                if self.status and wake - last_status > 5e8:
                    last_status = wake
                    self._status_line(state, tick, lat, missed, dec, t0, wake)
                if stop_at is not None and wake >= stop_at:
                    break
                tick += 1
                deadline += period
        finally:
            gc.enable()
            gc.unfreeze()
            for s, h in old.items():
                signal.signal(s, h)
            if self.log is not None:
                self.log.close()
            if self.status:
                sys.stderr.write("\n" if sys.stderr.isatty() else "")
        if self.log is not None and self.log.error and code == 0:
            code, reason = 1, self.log.error
        return RunResult(code, reason, self._stats(lat, perr, missed, dec, tick))

    def _log(self, row, tick, wake, t0, t_dev, seq, state, flags, missed, dec, latency, perr, y, iy, iym, iu, iuc, u):
        if self.log is None:
            return
        st = dec.stats
        row[0] = wake  # CLOCK_MONOTONIC [ns] (perf_counter_ns on Linux): comparable with other processes
        row[1] = t_dev
        row[2] = seq
        row[3] = tick
        row[4] = state
        row[5] = flags
        row[6] = (self.k_ctrl - 1) * self.dt if flags & F_STEPPED else math.nan
        row[7] = missed
        row[8] = st.bad
        row[9] = st.lost
        row[10] = latency
        row[11] = perr
        m = self.m
        for i in range(m):
            row[iy + i] = y[i]
            row[iym + i] = self.ym[i] if flags & F_STEPPED else math.nan
            row[iu + i] = u[i]
            row[iuc + i] = self.u_cmd[i]
        lw = self.log
        lw.ring[lw.head % lw.capacity] = row
        lw.head += 1

    def _status_line(self, state, tick, lat, missed, dec, t0, now) -> None:
        el = (now - t0) * 1e-9
        p99 = np.percentile(lat[-2000:], 99) * 1e-3 if lat else math.nan
        line = (
            f"rig: {('DISARMED', 'ARMED', 'FAULT')[state]:8s} t={el:7.2f}s rate={tick / max(el, 1e-9):7.1f}Hz "
            f"p99 read->write={p99:6.1f}us missed={missed} bad={dec.stats.bad} lost={dec.stats.lost}"
        )
        sys.stderr.write(("\r" + line) if sys.stderr.isatty() else line + "\n")
        sys.stderr.flush()

    def _stats(self, lat, perr, missed, dec, tick) -> dict[str, Any]:
        def pct(v: list[int]) -> dict[str, float]:
            if not v:
                return {}
            a = np.asarray(v) * 1e-3
            return {k: float(np.percentile(a, q)) for k, q in (("p50", 50), ("p99", 99), ("p99.9", 99.9))} | {
                "max": float(a.max())
            }

        # on time: woke within 10 % of a period of its deadline; a skipped tick is late
        n_on = int(np.sum(np.abs(np.asarray(perr)) < 0.1 * self.dt * 1e9)) if perr else 0
        on_time = n_on / (len(perr) + missed) if perr else math.nan
        st = dec.stats
        return {
            "ticks": tick + 1,
            "missed": missed,
            "on_time_share": on_time,
            "latency_us": pct(lat),
            "period_error_us": pct([abs(p) for p in perr]),
            "frames": st.frames,
            "lost": st.lost,
            "duplicate": st.duplicate,
            "bad_crc": st.bad_crc,
            "bad_header": st.bad_header,
            "garbage_bytes": st.garbage_bytes,
        }


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def warn_latency_timer(url: str) -> None:
    """Warn when a USB-serial adapter's latency timer is above 1 ms (FTDI's default is 16 ms)."""
    from risefly.rig.transport import usb_latency_timer

    ms = usb_latency_timer(url)
    if ms is not None and ms > 1:
        warnings.warn(
            f"{url}: USB latency timer is {ms} ms (frames arrive in {ms} ms bursts); set it to 1 ms: "
            f"echo 1 > /sys/bus/usb-serial/devices/{os.path.basename(os.path.realpath(url))}/latency_timer",
            stacklevel=2,
        )
