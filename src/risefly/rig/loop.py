"""The real-time loop of ``risefly rig run``: read -> update -> write at a fixed rate, safely.

Timing: deadline-based (next deadline = previous + period, so no drift), a sleep to
``spin_s`` before the deadline then a busy-wait on ``time.perf_counter_ns``, in which the tick is
rehearsed on copies of its arrays ``REHEARSE_S`` before the deadline (:meth:`RigLoop.rehearse`: the
real tick then finds its code and data in the caches); the first deadline is
aligned to the arrival of the device's frames (``align`` periods after one). A tick that wakes a
whole period late skips the missed ticks (counted; the controller and reference model catch up with
the last measurement held), and the run stops safely once ``max_missed_ticks`` are spent (the
overrun policy of ros2_control and Simulink Desktop Real-Time). Garbage collection is frozen and
disabled while the loop runs; SCHED_FIFO, CPU affinity and locked memory are requested when asked
for (a warning, not a failure, when not permitted); the memory is unlocked again once the real-time
phase ends (:func:`unlock_memory`).

States: DISARMED (reading, sending the safe command with ARMED = 0) -> ARMED after ``arm_after``
valid frames in a row (controller reset, t = 0) -> FAULT (latched). Every fault sends the safe
command at the tick that detects it and keeps sending it for ``stop_hold`` seconds; the run then
ends with a one-line reason (exit 1). Faults: no valid frame for ``silent_ticks`` periods,
``max_bad_frames`` bad frames in a row, a measurement non-finite or outside its range, a non-finite
controller output, the overrun budget spent, the device's watchdog reported, the link closed, the
log failing (a full disk), SIGINT/SIGTERM.

Between the read and the write syscalls a tick is one compiled call (:mod:`risefly.rig.tick`):
decode, checks, the faults a frame shows, arming, the scenario's controller through
:func:`risefly.fdm.sample.flight_sample` (the same compiled kernel as the simulations, the exact
ZOH step of the reference model (3.1), the command clipped to the ``[rig]`` limits with the robust
family's anti-windup), the rate limit, the encoder and the log record. This class keeps the clock,
the syscalls, the faults only the host sees (overrun, signal, log) and the one-line messages.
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

from risefly.errors import InputError
from risefly.fdm.sample import REF_SIGNALS, Law, RefModel
from risefly.jit import specialisation
from risefly.rig import protocol as proto
from risefly.rig import tick as tk
from risefly.rig.config import RigConfig
from risefly.rig.log import F_NEW, STATES, LogWriter
from risefly.rig.registers import starts
from risefly.rig.transport import Link
from risefly.zoh import zoh

DISARMED, ARMED, FAULT = tk.DISARMED, tk.ARMED, tk.FAULT

NS_PER_S, NS_PER_US = proto.NS_PER_S, proto.NS_PER_US
MS_PER_S = 1_000
#: mlockall(2) flags: lock what is mapped now and everything mapped later
MCL_CURRENT, MCL_FUTURE = 1, 2
#: how long the loop waits for the device's first valid frame [s], in steps of HELLO_WAIT_S
FIRST_FRAME_S, HELLO_WAIT_S = 3.0, 0.1
#: shortest wait for a frame in lockstep before the tick counts the link silent [s]
LOCKSTEP_WAIT_S = 1.0
#: the reference inputs are sampled this much past the run's end [s] (and two ticks more)
UM_MARGIN_S, UM_MARGIN_TICKS = 1.0, 2
#: the first, compiling run of :meth:`RigLoop.run` lays out its arrays for this long [s]
WARMUP_S = 1.0
#: the rehearsal of a tick runs this long before its deadline [s]: its cold cost is 10-90 us, and
#: what it brought into the caches is partly gone again after 300 us of spinning (performance page)
REHEARSE_S = 1.5e-4
#: most latencies and period errors kept for the run's percentiles (about 4 million each)
MAX_SAMPLES = 1 << 22
#: period of the status line [s], and the latencies of its p99 (the newest ones)
STATUS_S, STATUS_WINDOW = 0.5, 2000
#: a tick is on time when it woke within this share of a period of its deadline
ON_TIME_SHARE = 0.1
#: percentiles of the run's statistics
PERCENTILES = (("p50", 50), ("p99", 99), ("p99.9", 99.9))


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
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            notes.append(f"mlockall refused ({os.strerror(ctypes.get_errno())}); memory may be paged (raise memlock)")
    return notes


def unlock_memory() -> None:
    """Undo :func:`realtime_setup`'s ``mlockall`` (``munlockall``; harmless when nothing is locked).

    With ``MCL_FUTURE`` in force every later allocation and mapping is faulted in whole and pinned:
    the post-run reading of the log and its Parquet conversion (pandas, pyarrow) then reached 1.8 GB.
    """
    ctypes.CDLL(None, use_errno=True).munlockall()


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
    backend : {"numba", "c"}
        Who takes the controller sample: the compiled kernels (in the tick), or the exported C
        (:class:`risefly.export.binding.CFlightSample`, compiled on demand) between two tick calls.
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
        backend: str = "numba",
    ) -> None:
        from risefly.controllers.dispatch import kind_tag
        from risefly.fdm.sample import anti_windup_fields

        self.scen, self.rig, self.link = scenario, rig, link
        self.lockstep, self.status = lockstep, status
        self.spin_ns = int(spin_s * NS_PER_S)
        self.rehearse_ns = min(int(REHEARSE_S * NS_PER_S), self.spin_ns)
        if backend not in ("numba", "c"):
            raise InputError(f"unknown backend {backend!r}: use numba or c")
        self.backend = backend
        plant, ref, ctrl = scenario.plant, scenario.reference, scenario.controller
        self.m = plant.m
        self.dt = rig.period
        self.meas_pos, self.cmd_pos = rig.in_plant_order(plant)
        self.ctrl = ctrl
        self.tag = kind_tag(ctrl.kind)
        self.params = ctrl.params()
        self.Ad, self.Bd = zoh(ref.A_m, ref.B_m, self.dt, what="the reference model")
        self.Am, self.Bm = np.ascontiguousarray(ref.A_m), np.ascontiguousarray(ref.B_m)
        self.C = np.ascontiguousarray(plant.C)
        self.reference = ref
        self.reads_ref = bool(ctrl.reads & {"x_m", "x"})
        self.anti_windup = anti_windup_fields(ctrl)  # by field name, as in flight (fdm.sample)
        cmds = [rig.commands[j] for j in self.cmd_pos]
        meas = [rig.measurements[j] for j in self.meas_pos]
        self.limits = np.array([c.high for c in cmds])
        self.rate_dt = np.array([c.rate_limit * self.dt for c in cmds])
        self.safe_plant = np.array([c.safe for c in cmds])
        self.safe_raw = tuple((c.safe - c.offset) / c.scale for c in rig.commands)
        self.m_low = [c.low for c in meas]
        self.m_high = [c.high for c in meas]
        self._cfg = {
            "dt": self.dt, "m_scale": [c.scale for c in meas], "m_off": [c.offset for c in meas],
            "m_low": self.m_low, "m_high": self.m_high, "rate_dt": self.rate_dt,
            "safe": self.safe_plant, "c_off": [c.offset for c in rig.commands],
            "c_scale": [c.scale for c in rig.commands],
        }  # fmt: skip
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
            "backend": backend,
            "columns": list(tk.log_columns(plant.outputs, plant.inputs)),
        }
        self.width = len(self.header["columns"])
        self.col = starts(tk.ROW, {"m": plant.m, "mu": ctrl.m})  # where each log column starts
        self.log = LogWriter(log_path, self.header, self.width) if log_path else None
        self._stop_signal: str | None = None
        self.c_sample = None
        if backend == "c":
            from risefly.export.binding import CFlightSample

            self.c_sample = CFlightSample(ctrl, ref, plant.C, self.dt)  # refuses lqr & co. in one line

    # -- controller ---------------------------------------------------------------------------------
    def _prepare(self, duration: float) -> None:
        """Lay out the compiled tick's arrays for a run of ``duration`` [s] after arming."""
        rig, plant, ref = self.rig, self.scen.plant, self.reference
        n_meas = len(rig.measurements)
        ints = {
            "done_tick": int(round(duration / self.dt)),
            "arm_after": rig.arm_after,
            "silent_ticks": rig.silent_ticks,
            "max_bad": rig.max_bad_frames,
            "fsize": proto.frame_size(n_meas),
            "cmd_seq": 1,  # 0 is the hello frame's: a repeated 0 is a duplicate to the device
            "seq": -1,  # no frame used yet (the log's seq and t_dev_us columns)
            "t_dev": -1,
        }
        dims = {"m": plant.m, "mu": self.ctrl.m, "nc": len(rig.commands), "n": ref.n,
                "nref": REF_SIGNALS * ref.n if self.reads_ref else 0, "width": self.width}  # fmt: skip
        self.arrays = tk.TickArrays(dims, self._cfg, ints, self.meas_pos, self.cmd_pos)
        self.ist = self.arrays.ist
        v = self.arrays.views
        self.y, self.u_out, self.u_cmd, self.u_sat, self.ym = v.y, v.u_out, v.u_cmd, v.u_sat, v.ym
        self.row = v.row
        v.wire_u[:] = self.safe_raw
        v.u_out[:] = self.safe_plant
        v.u_prev[:] = self.safe_plant
        self.dec = proto.Decoder(kind=proto.MEASUREMENT, n_values=n_meas)
        self.meta, self.vals = np.zeros((1, proto.M_SIZE), dtype=np.int64), np.zeros((1, proto.MAX_VALUES))
        self.wire = self.arrays.wire
        self._decoding = tk.Decoding(buf=self.dec.buffer, state=self.dec.state, meta=self.meta, vals=self.vals)
        self._reset_controller(duration + UM_MARGIN_S)

    def _reset_controller(self, horizon_s: float) -> None:
        self.state = self.ctrl.initial_state()
        v = self.arrays.views
        v.xm[:] = self.reference.x_m0
        v.ref[:] = 0.0
        steps = int(math.ceil(horizon_s / self.dt)) + UM_MARGIN_TICKS
        self.um = np.ascontiguousarray(self.reference.sample_inputs(np.arange(steps) * self.dt))
        self.ist[tk.I.k_ctrl] = 0
        law = Law(params=self.params, state=self.state, limits=self.limits, anti_windup=self.anti_windup)
        model = RefModel(A=self.Am, B=self.Bm, C=self.C, Ad=self.Ad, Bd=self.Bd)
        # the tick's arguments, but for the bytes read: the same arrays for the whole run
        self._tick_args = (self._decoding, self.arrays.registers, law, model, self.um)
        self._rig_tick = specialisation(tk.rig_tick, self.tag, b"", *self._tick_args)
        spins = not self.lockstep and self.c_sample is None
        self._rehearsal = self._shadow() if self.rig.rehearse and spins else None
        if self.c_sample is not None:
            self.c_sample.reset()
            self._c_at = self.c_sample.bind(self.y, self.limits, v.xm, self.ym, self.u_cmd, self.u_sat)
            self._um_at, self._um_stride = self.um.ctypes.data, self.um.strides[0]

    @property
    def k_ctrl(self) -> int:
        """Controller samples taken since arming (the next one is at t = k_ctrl dt)."""
        return int(self.ist[tk.I.k_ctrl])

    def _tick(self, mode: int, data: bytes = b"") -> None:
        """One call of the compiled tick in ``mode`` (:mod:`risefly.rig.tick`)."""
        self.ist[tk.I.mode] = mode
        self._rig_tick(self.tag, data if type(data) is bytes else bytes(data), *self._tick_args)

    def _shadow(self) -> tuple[Any, tuple, tuple]:
        """The compiled copy of the rehearsal, its arguments, and the tick's arguments on the copies.

        :func:`risefly.rig.tick.rehearsed_arrays` lists the arrays the tick writes; each gets a
        copy, and the arrays it only reads (the configuration, the controller's parameters, the
        reference model, u_m) are shared. Each copy has its original's numba type (asserted), so
        the tick's own specialisation runs on them.
        """
        from numba import typeof

        dec, regs, law, model, um = self._tick_args
        real = tk.rehearsed_arrays(dec, regs, law)
        c = tuple(a.copy() for a in real)
        shadow_dec = tk.Decoding(*c[:4])
        shadow_regs = regs._replace(ist=c[4], work=c[5], wire=c[6])
        tick_args = (shadow_dec, shadow_regs, law._replace(state=c[7]), model, um)
        placed = all(a is b for a, b in zip(tk.rehearsed_arrays(*tick_args[:3]), c, strict=True))
        if not placed or any(typeof(a) != typeof(b) for a, b in zip(real, c, strict=True)):
            raise AssertionError("the rehearsal's copies are not the tick's arrays' own copies")
        return specialisation(tk.copy_for_rehearsal, real, c), (real, c), tick_args

    def rehearse(self, data: bytes) -> None:
        """Run the next tick on copies of its arrays (:meth:`_shadow`), changing nothing real.

        Called in the spin window, ``REHEARSE_S`` before a deadline, with the bytes of the last
        read: after a sleep the tick's machine code, its branch history and its arrays are out of
        the caches, and the first read -> write of a period paid for bringing them back. The copies
        are refreshed from the real arrays first (which reads those into the cache too), then the
        tick runs in the mode a normal tick has (``READ | WRITE``). ``[rig] rehearse = false`` turns
        it off; the lockstep loop and the C backend do not rehearse (no spin window; the C sample has
        state of its own).
        """
        if self._rehearsal is None:
            return
        copy, copy_args, tick_args = self._rehearsal
        copy(*copy_args)
        self._rig_tick(self.tag, data if type(data) is bytes else bytes(data), *tick_args)

    def wait_until(self, deadline: int, data: bytes) -> int:
        """Wait for ``deadline`` [ns, ``time.perf_counter_ns``]; the wake-up time.

        A sleep to ``spin_s`` before it, then a busy-wait, in which the tick is rehearsed on the
        last read's ``data`` ``REHEARSE_S`` before the deadline (:meth:`rehearse`; skipped when the
        loop woke with less than half of that left).
        """
        now = time.perf_counter_ns()
        if deadline - now > self.spin_ns:
            time.sleep((deadline - now - self.spin_ns) / NS_PER_S)
        if self._rehearsal is not None:
            while time.perf_counter_ns() < deadline - self.rehearse_ns:
                pass
            if deadline - time.perf_counter_ns() > self.rehearse_ns // 2:
                self.rehearse(data)
        while time.perf_counter_ns() < deadline:
            pass
        return time.perf_counter_ns()

    def _c_sample(self) -> None:
        """The exported C's sample at t = k dt on y (fills u_cmd, u_sat, y_m, advances x_m)."""
        k = min(self.k_ctrl, self.um.shape[0] - 1)
        self._c_at(self._um_at + k * self._um_stride)  # pointers bound once in _reset_controller

    def _step_controller(self, y: np.ndarray) -> None:
        """One controller sample at t = k dt holding ``y`` (fills u_cmd, u_sat, y_m), as a catch-up tick."""
        self.y[:] = y
        if self.c_sample is not None:
            self._c_sample()
            self._tick(tk.CATCHUP | tk.EXTERNAL)
        else:
            self._tick(tk.CATCHUP)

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
        self._prepare(WARMUP_S)
        self._step_controller(np.zeros(self.scen.plant.m))  # compile (or load from numba's cache) first
        self._prepare(duration)
        ist, row, wire = self.ist, self.row, self.wire
        c_sample = self.c_sample
        dec = self.dec
        main = threading.current_thread() is threading.main_thread()  # handlers only work there
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
        period = int(round(self.dt * NS_PER_S))
        hold = int(rig.stop_hold * NS_PER_S)
        lat: list[int] = []
        perr: list[int] = []
        reason, code = "", 0
        tick = missed = last_status = 0
        stop_at: int | None = None
        link_error = ""
        data = b""  # the last read's bytes, which the next rehearsal feeds the tick

        gc.collect()  # tens of ms with numba loaded: before the first deadline, not after
        gc.freeze()
        gc.disable()
        # wait for the device's stream, then align the ticks to it
        t_start = time.perf_counter_ns()
        hello = proto.encode(proto.COMMAND, 0, 0, self.safe_raw, 0)
        while not ist[tk.I.pending]:
            self.link.write(hello)  # a UDP device learns the host's address from it
            if self.link.wait(HELLO_WAIT_S):
                count = dec.feed_newest(self.link.read(), self.meta, self.vals)
                ist[tk.I.pending] = count > 0  # the newest frame waits in meta/vals for the first tick
            if self._stop_signal or time.perf_counter_ns() - t_start > FIRST_FRAME_S * NS_PER_S:
                gc.enable()
                gc.unfreeze()
                for s, h in old.items():
                    signal.signal(s, h)
                why = f"no valid frame within {FIRST_FRAME_S:g} s"
                if self._stop_signal:
                    why = f"stopped by {self._stop_signal}"
                return RunResult(1, f"{why} from {self.link.description} (device running? right baud and channels?)")
        t0 = time.perf_counter_ns()
        deadline = t0 + int(rig.align * period) if not self.lockstep else t0
        ist[tk.I.garbage_mark] = dec.state[proto.D.garbage]
        try:
            while True:
                # ---- wait for the deadline: sleep, then spin
                if not self.lockstep:
                    wake = self.wait_until(deadline, data)
                    late = (wake - deadline) // period
                else:  # lockstep: answer each frame as it comes
                    if not ist[tk.I.pending] and not self.link.wait(max(rig.silent_ticks * self.dt, LOCKSTEP_WAIT_S)):
                        ist[tk.I.silent] = rig.silent_ticks - 1
                    wake = time.perf_counter_ns()
                    late = 0
                    deadline = wake
                if late > 0:
                    missed += late
                    deadline += late * period
                    tick += late
                ist[tk.I.tick], ist[tk.I.wake_ns], ist[tk.I.t_us] = tick, wake, (wake - t0) // NS_PER_US
                ist[tk.I.missed], ist[tk.I.perr] = missed, 0 if self.lockstep else wake - deadline
                # ---- read
                ist[tk.I.pre_link] = 0
                try:
                    data = self.link.read()
                except ConnectionError as exc:
                    data, link_error = b"", f"link lost: {exc}"
                    ist[tk.I.pre_link] = tk.FAULT_LINK
                t_read = time.perf_counter_ns()
                # faults the host sees itself, latched after the frame's own checks
                if missed > rig.max_missed_ticks:
                    ist[tk.I.pre_host] = tk.FAULT_OVERRUN
                elif self._stop_signal:
                    ist[tk.I.pre_host] = tk.FAULT_SIGNAL
                elif self.log is not None and self.log.error:
                    ist[tk.I.pre_host] = tk.FAULT_LOG
                else:
                    ist[tk.I.pre_host] = 0
                # ---- decode, check, arm, update, encode: one compiled call
                if late <= 0 and c_sample is None:
                    self._tick(tk.READ | tk.WRITE, data)
                    fault = ist[tk.I.fault]
                else:
                    self._tick(tk.READ, data)
                    fault = ist[tk.I.fault]
                    if late > 0 and ist[tk.I.state] == tk.ARMED and not ist[tk.I.armed_now]:
                        for _ in range(late):  # skipped ticks: hold the last measurement
                            self._step_controller(self.y)
                            self._append(row, 0)
                    if c_sample is not None and ist[tk.I.state] == tk.ARMED:
                        self._c_sample()
                        self._tick(tk.WRITE | tk.EXTERNAL)
                    else:
                        self._tick(tk.WRITE)
                    fault = fault or ist[tk.I.fault]
                # ---- write
                try:
                    self.link.write(wire)
                except ConnectionError as exc:
                    if ist[tk.I.state] != tk.FAULT:
                        ist[tk.I.state] = row[self.col.state] = tk.FAULT
                        fault, link_error = tk.FAULT_LINK, f"link lost: {exc}"
                t_write = time.perf_counter_ns()
                latency = t_write - t_read
                if fault:
                    reason, code = self._reason(fault, link_error), 0 if fault == tk.FAULT_DONE else 1
                    stop_at = wake + hold
                if ist[tk.I.flags] & F_NEW and len(lat) < MAX_SAMPLES:
                    lat.append(latency)
                if not self.lockstep and len(perr) < MAX_SAMPLES:
                    perr.append(wake - deadline)
                self._append(row, latency)
                # ---- status, stop
                if self.status and wake - last_status > STATUS_S * NS_PER_S:
                    last_status = wake
                    self._status_line(int(ist[tk.I.state]), tick, lat, missed, dec, t0, wake)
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

    def _reason(self, fault: int, link_error: str) -> str:
        """The one-line message of a fault latched by the tick (formatted after the write)."""
        ist, rig = self.ist, self.rig
        if fault == tk.FAULT_RANGE:
            i = int(ist[tk.I.bad_i])
            plant = self.scen.plant
            return (
                f"measurement {plant.outputs[i]} = {self.y[i]:g} {plant.output_units[i]} outside its range "
                f"[{self.m_low[i]:g}, {self.m_high[i]:g}] (seq {ist[tk.I.seq]})"
            )
        if fault == tk.FAULT_WATCHDOG:
            return "the device's watchdog fired (commands arrived too late): outputs at safe"
        if fault == tk.FAULT_BAD_RUN:
            return f"{ist[tk.I.bad_run]} bad frames in a row (bad CRC, bad header or garbage) from the device"
        if fault == tk.FAULT_SILENT:
            silent = int(ist[tk.I.silent])
            return f"no valid frame for {silent} periods ({silent * self.dt * MS_PER_S:.1f} ms): link silent"
        if fault == tk.FAULT_NONFINITE:
            return f"controller output non-finite at t = {(ist[tk.I.tick] - ist[tk.I.arm_tick]) * self.dt:.3f} s"
        if fault == tk.FAULT_DONE:
            return "done"
        if fault == tk.FAULT_OVERRUN:
            return f"overrun budget spent: {ist[tk.I.missed]} ticks missed (max_missed_ticks = {rig.max_missed_ticks})"
        if fault == tk.FAULT_SIGNAL:
            return f"stopped by {self._stop_signal}"
        if fault == tk.FAULT_LOG:
            return str(self.log.error) if self.log is not None else "log failed"
        return link_error

    def _append(self, row: np.ndarray, latency: int) -> None:
        """Append the tick's log record (filled by the compiled tick) to the log's ring."""
        lw = self.log
        if lw is None:
            return
        row[self.col.latency_ns] = latency
        lw.ring[lw.head % lw.capacity] = row
        lw.head += 1

    def _status_line(self, state, tick, lat, missed, dec, t0, now) -> None:
        el = (now - t0) / NS_PER_S
        p99 = np.percentile(lat[-STATUS_WINDOW:], 99) / NS_PER_US if lat else math.nan
        line = (
            f"rig: {STATES[state]:8s} t={el:7.2f}s rate={tick / max(el, 1 / NS_PER_S):7.1f}Hz "
            f"p99 read->write={p99:6.1f}us missed={missed} bad={dec.stats.bad} lost={dec.stats.lost}"
        )
        sys.stderr.write(("\r" + line) if sys.stderr.isatty() else line + "\n")
        sys.stderr.flush()

    def _stats(self, lat, perr, missed, dec, tick) -> dict[str, Any]:
        def pct(v: list[int]) -> dict[str, float]:
            if not v:
                return {}
            a = np.asarray(v) / NS_PER_US
            return {k: float(np.percentile(a, q)) for k, q in PERCENTILES} | {"max": float(a.max())}

        # on time: woke within ON_TIME_SHARE of a period of its deadline; a skipped tick is late
        n_on = int(np.sum(np.abs(np.asarray(perr)) < ON_TIME_SHARE * self.dt * NS_PER_S)) if perr else 0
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
