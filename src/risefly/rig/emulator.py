"""A rig emulator: the scenario's plant in real time behind the rig protocol, with injectable faults.

``risefly rig emulate SCENARIO`` runs in its own process and serves the protocol on a
pseudo-terminal (``os.openpty`` in raw mode; it prints the path for ``rig run --connect``) or a UDP
port. It integrates the plant x' = A x + f(x, t) + B u + d(t) (2.1) (the twin rotor (2.14) by
default, any risefly plant) with an exact zero-order-hold step of ``[rig.emulator] substep``, the
command held between arrivals, and models what a real device adds: Gaussian sensor noise, encoder
quantisation, a transport delay, a fan-like disturbance, bytes paced at the baud rate (a sample
taken while the line is still busy replaces the unsent one: stale data is dropped as a UART
would).

Like a Quanser HIL board it keeps its own watchdog: while armed, no valid command for
``device_watchdog`` seconds sends the motors to the safe command, latched (flag WATCHDOG) until a
command with ARMED = 0 arrives. It timestamps every command it receives (CLOCK_MONOTONIC, shared
with the host on one machine) and can write those timestamps, its own sends and its faults to a
JSON-lines file (``--record``), so tests measure the host's reaction from the device side.

In lockstep mode the device waits for one command after each measurement and advances the plant by
exactly one period: deterministic, faster than real time.
"""

from __future__ import annotations

import gc
import json
import math
import os
import select
import signal
import socket
import sys
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from risefly.errors import InputError
from risefly.jit import exact_loop
from risefly.netaddress import parse_address
from risefly.rig import protocol as proto
from risefly.rig.config import RigConfig
from risefly.rig.transport import READ_MAX
from risefly.zoh import zoh

FAULT_KINDS = ("off", "stuck", "garbage", "corrupt", "wrong", "slow", "delayed", "intermittent", "disconnect")
#: a fault's parameters when its text leaves them out
FAULT_DEFAULTS: dict[str, dict[str, float]] = {
    "wrong": {"value": math.nan},
    "slow": {"factor": 4.0},
    "delayed": {"by": 0.02},
    "intermittent": {"p": 0.5},
}
_FAULT_HELP = {
    "off": "no measurement frames (a silent link)",
    "stuck": "a frozen sensor: channel (default all) keeps its value",
    "garbage": "random bytes instead of frames",
    "corrupt": "frames with one flipped bit (bad CRC)",
    "wrong": f"channel reads value (nan, inf or a number, default {FAULT_DEFAULTS['wrong']['value']:g})",
    "slow": f"one frame every factor periods (default {FAULT_DEFAULTS['slow']['factor']:g})",
    "delayed": f"frames late by `by` seconds (default {FAULT_DEFAULTS['delayed']['by']:g})",
    "intermittent": f"each frame dropped with probability p (default {FAULT_DEFAULTS['intermittent']['p']:g})",
    "disconnect": "the link closes (the pty's master end, or the UDP socket)",
}
#: a sample STALL_PERIODS periods late is recorded as the device's own stall; one RESYNC_PERIODS
#: late resynchronises the device's clock instead of catching up
STALL_PERIODS, RESYNC_PERIODS = 2, 10
#: the GIL switch interval while serving [s] (the record's writer thread gives the GIL back within it)
SERVE_SWITCH_S = 1e-4
#: how often the lockstep device looks for the host's hello [s]
HELLO_POLL_S = 0.1


@dataclass
class Fault:
    """One injected fault: ``kind`` from ``at`` [s after arming] for ``duration`` [s] (inf: for ever)."""

    kind: str
    at: float = 1.0
    duration: float = math.inf
    params: dict[str, float] = field(default_factory=dict)

    def active(self, t: float) -> bool:
        """Whether the fault acts at ``t`` (seconds since the device was first armed)."""
        return self.at <= t < self.at + self.duration


def parse_fault(text: str) -> Fault:
    """Parse ``KIND[:key=value,...]`` (keys ``at``, ``for``, and the kind's own).

    Examples: ``wrong:at=1,channel=0,value=nan``, ``off:at=2``, ``corrupt:at=1,for=0.05``.
    """
    kind, _, rest = text.partition(":")
    if kind not in FAULT_KINDS:
        raise InputError(f"unknown fault {kind!r}; use one of {', '.join(FAULT_KINDS)}")
    fault = Fault(kind)
    for item in filter(None, rest.split(",")):
        key, sep, val = item.partition("=")
        if not sep:
            raise InputError(f"fault {text!r}: write key=value, got {item!r}")
        try:
            num = float(val)
        except ValueError:
            raise InputError(f"fault {text!r}: {key} must be a number (or nan/inf), got {val!r}") from None
        if key == "at":
            fault.at = num
        elif key == "for":
            fault.duration = num
        else:
            fault.params[key] = num
    return fault


def _param(fault: Fault, key: str) -> float:
    """Parameter ``key`` of ``fault``, or its default (:data:`FAULT_DEFAULTS`)."""
    return fault.params.get(key, FAULT_DEFAULTS[fault.kind][key])


@exact_loop
def _advance(Ad, Bd, Gd, x, u, d, steps, scratch):  # pragma: no cover (compiled)
    """``steps`` exact ZOH steps x <- Ad x + Bd u + Gd d (u and the derivative disturbance d held)."""
    n = x.shape[0]
    for _ in range(steps):
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += Ad[i, j] * x[j] + Gd[i, j] * d[j]
            for j in range(u.shape[0]):
                acc += Bd[i, j] * u[j]
            scratch[i] = acc
        for i in range(n):
            x[i] = scratch[i]


class PlantModel:
    """The plant integrated in time with a held command, plus sensor and fan models."""

    def __init__(self, scenario: Any, rig: RigConfig, h: float) -> None:
        plant = scenario.plant
        self.plant = plant
        self.rig = rig
        self.h = h
        self.Ad, self.Bd, self.Gd = zoh(plant.A, plant.B, h, integral=True, what="the rig plant")
        self.nonlinear = bool(plant.nonlinear or plant.gust is not None or plant.extra_f is not None)
        self.x = np.array(scenario.x0, dtype=float)
        self.u = np.zeros(plant.m)  # plant-input order
        self.d = np.zeros(plant.n)
        self._scratch = np.zeros(plant.n)
        self.t = 0.0  # plant time [s]
        self._dg = -1.0
        self.meas_idx = [plant.output_index(c.name) for c in rig.measurements]
        self.cmd_idx = [plant.input_index(c.name) for c in rig.commands]
        em = rig.emulator
        self.rng = np.random.default_rng(em.seed)
        self.fan_state = plant.state_index(em.fan.state)
        self._w = 0.0
        _advance(self.Ad, self.Bd, self.Gd, self.x.copy(), self.u, self.d, 0, self._scratch)  # compile/load now

    def advance_to(self, t: float) -> None:
        """Integrate from the plant time to ``t`` (whole substeps) with the held command."""
        steps = int((t - self.t) / self.h)
        if steps <= 0:
            return
        if not self.nonlinear:
            _advance(self.Ad, self.Bd, self.Gd, self.x, self.u, self.d, steps, self._scratch)
        else:  # f(x, t) held over each substep (NumPy: slower, for plants with a nonlinear term)
            for k in range(steps):
                f = self.plant.f(self.x, self.t + k * self.h, self._dg) + self.d
                if self.plant.gust is not None:
                    self._dg = self._dg + self.h * self.plant.airspeed(self.x) if self._dg >= 0 else self._dg
                self.x = self.Ad @ self.x + self.Bd @ self.u + self.Gd @ f
        self.t += steps * self.h

    def set_command(self, wire_u: tuple[float, ...]) -> None:
        """Hold ``wire_u`` (wire order, physical units) from now on."""
        for i, j in enumerate(self.cmd_idx):
            self.u[j] = wire_u[i]

    def update_fan(self, t: float, dt: float) -> None:
        """The fan's derivative disturbance at ``t`` (an Ornstein-Uhlenbeck turbulence, time constant tau)."""
        fan = self.rig.emulator.fan
        if fan.amplitude == 0.0 or t < fan.onset:
            self.d[self.fan_state] = 0.0
            return
        a = math.exp(-dt / fan.tau)
        self._w = a * self._w + math.sqrt(1 - a * a) * float(self.rng.standard_normal())
        self.d[self.fan_state] = (
            fan.amplitude * (1 - math.exp(-(t - fan.onset) / fan.tau)) * (1 + fan.turbulence * self._w)
        )

    def sample(self) -> list[float]:
        """Measurements in wire order and device units: C x + noise, quantised, then scaled."""
        em = self.rig.emulator
        y = self.plant.C @ self.x
        out = []
        for i, ch in enumerate(self.rig.measurements):
            v = float(y[self.meas_idx[i]])
            if em.noise[i] > 0:
                v += em.noise[i] * float(self.rng.standard_normal())
            if em.quantisation[i] > 0:
                v = round(v / em.quantisation[i]) * em.quantisation[i]
            out.append((v - ch.offset) / ch.scale)
        return out


class Recorder:
    """JSON lines of the device's events (commands received, frames sent, faults, watchdog).

    :meth:`event` only appends the event's fields to an in-memory queue; a writer thread
    (:meth:`start`) encodes the queued events and appends them to the file every ``flush_s``
    (10 ms by default), so readers see an event within about that delay and the serving loop never
    waits on JSON encoding or on the disk (writing a line per event on the serving path stalled the
    device at 1 kHz). :meth:`close` (the serving loop's end, on SIGTERM/SIGINT or its duration)
    writes everything still queued. On SIGKILL the events queued since the last flush, at most
    ``flush_s`` of them, are lost; whatever was written before is in the file (no buffer in user
    space; a torn last line is possible and readers drop it). Without a started thread (a
    :class:`Emulator` used in-process with no :meth:`Emulator.serve`) the events wait for
    :meth:`close`.
    """

    def __init__(self, path: str | None, flush_s: float = 0.01) -> None:
        self.path = path
        self.flush_s = flush_s
        self.error: str | None = None
        self._queue: deque[dict[str, Any]] = deque()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644) if path else -1

    def event(self, **fields: Any) -> None:
        """Queue one event (``t`` is CLOCK_MONOTONIC in ns)."""
        if self.fd >= 0:
            self._queue.append(fields)  # thread-safe; no encoding here

    def start(self) -> None:
        """Start the writer thread (it inherits the calling thread's scheduling: start it from the serving one)."""
        if self.fd >= 0 and self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="rig-emulator-record", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.flush_s):
            self._flush()

    def _flush(self) -> None:
        """Encode the queued events and append them (one write; the syscall releases the GIL)."""
        queue, lines = self._queue, []
        while queue:  # one event per iteration: the serving thread can take the GIL between two
            lines.append(json.dumps(queue.popleft(), allow_nan=True))
        if not lines or self.error:
            return
        view = memoryview(("\n".join(lines) + "\n").encode())
        try:
            while view:
                view = view[os.write(self.fd, view) :]
        except OSError as exc:
            self.error = f"--record {self.path}: {exc.strerror}"
            sys.stderr.write(f"risefly rig emulate: warning: {self.error}; events no longer recorded\n")

    def close(self) -> None:
        """Stop the writer, write everything still queued and close the file."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
        if self.fd >= 0:
            self._flush()
            os.close(self.fd)
            self.fd = -1


class Emulator:
    """The device: serve the protocol on ``fd`` (a pty master) or a UDP socket.

    Parameters
    ----------
    scenario : Scenario
    rig : RigConfig
    faults : list of Fault
    lockstep : bool
        Wait for one command after each measurement; advance exactly one period per command.
    record : str, optional
        JSON-lines event file.
    ideal : bool
        No noise, quantisation or delay (the plant alone).
    """

    def __init__(
        self,
        scenario: Any,
        rig: RigConfig,
        faults: list[Fault] | None = None,
        lockstep: bool = False,
        record: str | None = None,
        ideal: bool = False,
    ) -> None:
        if ideal:
            from dataclasses import replace

            m = len(rig.measurements)
            rig = replace(rig, emulator=replace(rig.emulator, noise=(0.0,) * m, quantisation=(0.0,) * m, delay=0.0))
        self.rig = rig
        self.lockstep = lockstep
        self.faults = faults or []
        self.period = rig.period
        self.model = PlantModel(scenario, rig, self.period if lockstep else min(rig.emulator.substep, self.period))
        self.rec = Recorder(record)
        self.decoder = proto.Decoder(kind=proto.COMMAND, n_values=len(rig.commands))
        self.safe = tuple(c.safe for c in rig.commands)
        self.model.set_command(self.safe)
        self.fd = -1
        self.sock: socket.socket | None = None
        self.peer: Any = None
        self.seq = 0
        self.armed = False
        self.ever_armed = False
        self.armed_at_ns = 0
        self.tripped = False
        self.last_cmd_ns = 0
        self.stuck: list[float] | None = None
        self.rng = np.random.default_rng(rig.emulator.seed + 1)
        self._running = True
        self._extra_ns = 0
        self.uart_dropped = 0  # samples replaced on a busy line
        self._frame_bits = proto.UART_BITS_PER_BYTE * proto.frame_size(len(rig.measurements))

    # -- links --------------------------------------------------------------------------------
    def open_pty(self) -> str:
        """Open a raw pseudo-terminal; returns the slave path the host connects to."""
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)  # a cooked pty waits for a newline: a hang, not an error
        os.set_blocking(master, False)
        self.fd, self._slave = master, slave  # keep the slave open: the host may reconnect
        return os.ttyname(slave)

    def open_udp(self, host: str, port: int) -> str:
        """Bind a UDP port; measurements go to the address the last command came from."""
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            raise InputError(f"cannot bind udp://{host}:{port}: {exc.strerror} (is another emulator on it?)") from None
        self.sock.setblocking(False)
        self.fd = self.sock.fileno()
        h, p = self.sock.getsockname()
        return f"udp://{h}:{p}"

    def _read(self) -> bytes:
        if self.sock is not None:
            out = b""
            while True:
                try:
                    data, self.peer = self.sock.recvfrom(READ_MAX)
                except (BlockingIOError, ConnectionRefusedError):
                    return out
                out += data
        try:
            return os.read(self.fd, READ_MAX)
        except (BlockingIOError, OSError):
            return b""

    def _write(self, data: bytes) -> None:
        try:
            if self.sock is not None:
                if self.peer is not None:
                    self.sock.sendto(data, self.peer)
            elif self.fd >= 0:
                os.write(self.fd, data)
        except (BlockingIOError, OSError):
            pass  # nobody reading, or a full buffer: the sample is lost, as on a UART

    # -- device logic ---------------------------------------------------------------------------
    def _t_fault(self, now_ns: int) -> float:
        return (now_ns - self.armed_at_ns) * proto.S_PER_NS if self.ever_armed else -math.inf

    def _on_bytes(self, data: bytes, now_ns: int) -> int:
        commands = 0
        for f in self.decoder.feed(data):
            commands += 1
            armed = bool(f.flags & proto.FLAG_ARMED)
            if self.tripped and not armed:
                self.tripped = False  # the host acknowledged: the latch clears
                self.rec.event(ev="watchdog_clear", t=now_ns)
            ok = armed and not self.tripped and all(math.isfinite(v) for v in f.values)
            if ok:
                u = tuple(
                    min(max(ch.scale * v + ch.offset, ch.low), ch.high)
                    for ch, v in zip(self.rig.commands, f.values, strict=True)
                )
                if not self.ever_armed:
                    self.ever_armed, self.armed_at_ns = True, now_ns
            else:
                u = self.safe
            self.armed = ok
            self.last_cmd_ns = now_ns
            self.model.set_command(u)
            self.rec.event(ev="cmd", t=now_ns, seq=f.seq, t_us=f.t_us, armed=armed, u=list(f.values),
                           applied=list(u))  # fmt: skip
        return commands

    def _measurement(self, now_ns: int, t_dev_us: int) -> bytes | None:
        """The frame to send for this sample, with the active faults applied (None: nothing sent)."""
        y = self.model.sample()
        tf = self._t_fault(now_ns)
        flags = (proto.FLAG_DEVICE_ARMED if self.armed else 0) | (proto.FLAG_WATCHDOG if self.tripped else 0)
        flags |= proto.FLAG_LOCKSTEP if self.lockstep else 0
        seq = self.seq
        self.seq += 1
        kinds = []
        for fault in self.faults:
            if not fault.active(tf):
                continue
            kinds.append(fault.kind)
            k, prm = fault.kind, fault.params
            if k == "off":
                self.rec.event(ev="meas", t=now_ns, seq=seq, fault="off", sent=False)
                return None
            if k == "intermittent" and self.rng.random() < _param(fault, "p"):
                self.rec.event(ev="meas", t=now_ns, seq=seq, fault="intermittent", sent=False)
                return None
            if k == "slow" and seq % int(_param(fault, "factor")):
                self.rec.event(ev="meas", t=now_ns, seq=seq, fault="slow", sent=False)
                return None
            if k == "delayed":
                self._extra_ns = int(_param(fault, "by") * proto.NS_PER_S)
            if k == "stuck":
                if self.stuck is None:
                    self.stuck = list(y)
                chans = [int(prm["channel"])] if "channel" in prm else range(len(y))
                for c in chans:
                    y[c] = self.stuck[c]
            if k == "wrong":
                chans = [int(prm["channel"])] if "channel" in prm else range(len(y))
                for c in chans:  # the value is physical: the device sends it in its own units
                    ch = self.rig.measurements[c]
                    y[c] = (_param(fault, "value") - ch.offset) / ch.scale
            if k == "garbage":
                raw = self.rng.integers(0, 256, proto.frame_size(len(y)), dtype=np.uint8).tobytes()
                self.rec.event(ev="meas", t=now_ns, seq=seq, fault="garbage", sent=True)
                return raw.replace(proto.MAGIC, b"\x00\x00")
        raw = proto.encode(proto.MEASUREMENT, seq, t_dev_us, y, flags)
        if "corrupt" in kinds:
            buf = bytearray(raw)
            buf[2 + int(self.rng.integers(len(buf) - 2))] ^= 1 << int(self.rng.integers(8))
            raw = bytes(buf)
        self.rec.event(ev="meas", t=now_ns, seq=seq, fault=",".join(kinds), sent=True, y=y)
        return raw

    def _check_disconnect(self, now_ns: int) -> bool:
        if self.fd < 0:
            return True
        for fault in self.faults:
            if fault.kind == "disconnect" and fault.active(self._t_fault(now_ns)):
                self.rec.event(ev="disconnect", t=now_ns)
                if self.sock is not None:
                    self.sock.close()
                    self.sock = None
                else:
                    os.close(self.fd)
                self.fd = -1
                return True
        return False

    def _watchdog(self, now_ns: int) -> None:
        if self.armed and now_ns - self.last_cmd_ns > self.rig.device_watchdog * proto.NS_PER_S:
            self.tripped, self.armed = True, False
            self.model.set_command(self.safe)
            self.rec.event(ev="watchdog", t=now_ns, last_cmd=self.last_cmd_ns, applied=list(self.safe))

    def stop(self, *_: Any) -> None:
        """Ask the serving loop to end (signal handler)."""
        self._running = False

    # -- serving loops ------------------------------------------------------------------------------
    def serve(self, duration: float = math.inf) -> None:
        """Serve until ``duration`` [s] passed or :meth:`stop` (SIGINT/SIGTERM)."""
        signal.signal(signal.SIGTERM, self.stop)
        signal.signal(signal.SIGINT, self.stop)
        # hardware has no garbage collector: with numba loaded a full collection takes 20-90 ms here,
        # long enough for the host to see a silent link; the serving loop only makes acyclic garbage
        gc.collect()
        gc.freeze()
        gc.disable()
        # the record's writer thread holds the GIL while it encodes: give it back within 0.1 ms, not 5 ms
        switch = sys.getswitchinterval()
        sys.setswitchinterval(SERVE_SWITCH_S)
        self.rec.start()
        try:
            (self._serve_lockstep if self.lockstep else self._serve_realtime)(duration)
        finally:
            gc.enable()
            gc.unfreeze()
            sys.setswitchinterval(switch)
            self.rec.event(
                ev="end", t=time.monotonic_ns(), watchdog=self.tripped, applied=self.model.u.tolist(),
                uart_dropped=self.uart_dropped,
            )  # fmt: skip
            self.rec.close()

    def _serve_realtime(self, duration: float) -> None:
        period_ns = int(round(self.period * proto.NS_PER_S))
        delay_ns = int(self.rig.emulator.delay * proto.NS_PER_S)
        tx_ns = int(self._frame_bits / self.rig.baud * proto.NS_PER_S)
        t0 = time.monotonic_ns()
        end = t0 + duration * proto.NS_PER_S
        next_sample = t0
        line_free = t0  # when the line has sent the last queued frame
        queue: deque[tuple[int, bytes, int]] = deque()  # (time its last byte arrives, frame, seq)
        while self._running and time.monotonic_ns() < end:
            now = time.monotonic_ns()
            wake = min(next_sample, queue[0][0]) if queue else next_sample
            if self.fd >= 0:
                r, _, _ = select.select([self.fd], [], [], max(wake - now, 0) * proto.S_PER_NS)
                now = time.monotonic_ns()
                if r:
                    data = self._read()
                    self.model.advance_to((now - t0) * proto.S_PER_NS)
                    self._on_bytes(data, now)
            else:
                time.sleep(max(wake - now, 0) * proto.S_PER_NS)
                now = time.monotonic_ns()
            self._watchdog(now)
            if now >= next_sample:
                if now - next_sample > STALL_PERIODS * period_ns:  # the device itself was late: say so in the record
                    self.rec.event(ev="stall", t=now, late_ns=now - next_sample)
                t = (next_sample - t0) * proto.S_PER_NS
                self.model.advance_to(t)
                self.model.update_fan(t, self.period)
                self._extra_ns = 0
                frame = self._measurement(now, (next_sample - t0) // proto.NS_PER_US)
                if self._check_disconnect(now):
                    frame = None
                    queue.clear()
                if frame is not None:
                    ready = next_sample + delay_ns + self._extra_ns
                    if queue and queue[-1][0] - tx_ns > ready:
                        # the older sample has not started on the line yet: it is stale, this one replaces it
                        start = queue.pop()[0] - tx_ns
                        self.uart_dropped += 1
                    else:
                        start = max(ready, line_free)
                    line_free = start + tx_ns
                    queue.append((line_free, frame, self.seq - 1))
                next_sample += period_ns
                if now - next_sample > RESYNC_PERIODS * period_ns:  # the emulator itself fell behind: resynchronise
                    next_sample = now + period_ns
            while queue and now >= queue[0][0]:
                _, frame, seq = queue.popleft()
                self._write(frame)
                self.rec.event(ev="tx", t=time.monotonic_ns(), seq=seq)  # detectable from here on

    def _serve_lockstep(self, duration: float) -> None:
        period_us = int(round(self.period * proto.US_PER_S))
        steps = int(round(duration / self.period)) if math.isfinite(duration) else -1
        k = 0
        while self._running and self.decoder.stats.frames == 0:  # the host says hello first
            r, _, _ = select.select([self.fd], [], [], HELLO_POLL_S)
            if r:
                self._on_bytes(self._read(), time.monotonic_ns())
        while self._running and k != steps:
            now = time.monotonic_ns()
            t = k * self.period
            self.model.update_fan(t, self.period)
            if self._check_disconnect(now):
                return
            frame = self._measurement(now, k * period_us)
            if frame is not None:
                self._write(frame)
                self.rec.event(ev="tx", t=time.monotonic_ns(), seq=self.seq - 1)
            # wait for one command; the watchdog counts real time here
            got = 0
            while self._running and not got:
                r, _, _ = select.select([self.fd], [], [], self.rig.device_watchdog)
                now = time.monotonic_ns()
                if r:
                    got = self._on_bytes(self._read(), now)
                self._watchdog(now)
                if self.tripped or frame is None:
                    break
            self.model.advance_to(t + self.period + 0.5 * self.model.h)
            k += 1


def main_emulate(scenario: Any, rig: RigConfig, args: Any) -> int:
    """``risefly rig emulate``: open the link, print its address on stdout, serve."""
    faults = [parse_fault(f) for f in (args.fault or [])]
    udp = parse_address(args.udp, "--udp", example="127.0.0.1:5600", bind=True) if args.udp is not None else None
    emu = Emulator(scenario, rig, faults, lockstep=args.lockstep, record=args.record, ideal=args.ideal)
    if udp is not None:
        address = emu.open_udp(*udp)
    else:
        address = emu.open_pty()
    if getattr(args, "rt_priority", 0):
        from risefly.rig.loop import realtime_setup

        for note in realtime_setup(args.rt_priority, None, False):  # hardware does not stall: try not to either
            sys.stderr.write(f"risefly rig emulate: warning: {note}\n")
    print(address, flush=True)
    sys.stderr.write(
        f"risefly rig emulate: {scenario.plant.name} at {rig.rate:g} Hz on {address}"
        f"{' (lockstep)' if args.lockstep else ''}; faults: {', '.join(f.kind for f in faults) or 'none'}\n"
    )
    emu.serve(args.duration if args.duration else math.inf)
    return 0
