"""The lockstep loop: the host's plant, one measurement frame to the firmware, one command frame back.

:class:`Session` boots the firmware and exchanges frames (the fault tests use it directly).
:func:`run_pil` closes the loop: :class:`FirmwareLink` has the stepping protocol of a risefly
controller, so :func:`risefly.engine.simulate_python` integrates the plant per sample exactly as
``risefly simulate --backend c`` does (same integrator, substeps, limits, noise, record), while the
firmware on the emulated M4 computes y_m, the command and its limit. Every measurement sent and every
command received is logged (:class:`PilLog`) for the replay.
"""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from risefly.errors import InputError, RiseflyError
from risefly.pil import frames as fr
from risefly.pil.firmware import WATCHDOG_MS, Firmware, build_firmware
from risefly.pil.qemu import Qemu, qemu_binary
from risefly.scenario import Scenario

__all__ = ["BOOT_TIMEOUT_S", "FirmwareLink", "PilError", "PilLog", "PilRun", "Session", "check_suitable", "run_pil"]

#: Real seconds QEMU gets to boot the firmware and send its hello frame.
BOOT_TIMEOUT_S = 10.0
#: Real seconds the firmware gets to answer one measurement frame.
ANSWER_TIMEOUT_S = 5.0


class PilError(RiseflyError):
    """A run-time fault of the PIL run (no boot, no answer, the firmware's watchdog): exit code 1."""

    exit_code = 1


class Session:
    """A booted firmware in QEMU: send measurement frames, read its frames.

    Parameters
    ----------
    firmware : Firmware
    boot_timeout : float
        Real seconds to wait for the hello frame (:class:`PilError` after).
    """

    def __init__(self, firmware: Firmware, boot_timeout: float = BOOT_TIMEOUT_S) -> None:
        self.firmware = firmware
        self.decoder = fr.Decoder()
        self.pending: list[fr.Frame] = []
        self.seq = 0
        self.qemu = Qemu(firmware.elf)
        try:
            hello = self.next_frame(boot_timeout)
            if hello is None or hello.kind != fr.HELLO:
                raise PilError(f"the firmware sent no hello frame within {boot_timeout:g} s: QEMU did not boot it")
            self.hello = hello
        except BaseException:
            self.qemu.stop()
            raise

    def send(self, values: list[float] | tuple[float, ...], flags: int = 0) -> None:
        """Send one measurement frame."""
        self.qemu.write(fr.encode(fr.MEASUREMENT, self.seq, list(values), flags))
        self.seq += 1

    def send_raw(self, data: bytes) -> None:
        """Send bytes as they are (corrupted frames in the fault tests)."""
        self.qemu.write(data)

    def next_frame(self, timeout: float) -> fr.Frame | None:
        """The next frame from the firmware within ``timeout`` real seconds, or None."""
        deadline = time.monotonic() + timeout
        while not self.pending:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            data = self.qemu.read(left)
            if data:
                self.pending += self.decoder.feed(data)
        return self.pending.pop(0)

    def exchange(self, values: list[float] | tuple[float, ...], flags: int = 0, timeout: float = ANSWER_TIMEOUT_S):
        """Send one measurement and return the firmware's answer (:class:`PilError` if none comes)."""
        self.send(values, flags)
        frame = self.next_frame(timeout)
        if frame is None:
            raise PilError(f"the firmware did not answer measurement frame {self.seq - 1} within {timeout:g} s")
        return frame

    def stats(self) -> dict[str, float]:
        """The firmware's stack high-water mark and frame counters (a stats frame)."""
        frame = self.exchange([], fr.FLAG_STATS)
        if frame.kind != fr.STATS:
            raise PilError(f"the firmware answered a stats request with a frame of type {frame.kind:#x}")
        keys = ("stack_used", "stack_size", "frames_ok", "bad_crc", "bad_header", "watchdog_latched")
        return dict(zip(keys, frame.values, strict=True)) | {"last_tick_ticks": float(frame.aux)}

    def close(self) -> None:
        """Stop QEMU (idempotent)."""
        self.qemu.stop()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class PilLog:
    """Every measurement sent and command received, one row per sample."""

    y: list[np.ndarray] = field(default_factory=list)  #: y as sent (with the scenario's sensor noise)
    u_m: list[np.ndarray] = field(default_factory=list)
    u_app: list[np.ndarray] = field(default_factory=list)
    u_cmd: list[np.ndarray] = field(default_factory=list)
    y_m: list[np.ndarray] = field(default_factory=list)
    ref_ticks: list[int] = field(default_factory=list)  #: timer ticks of the reference-model step
    ctrl_ticks: list[int] = field(default_factory=list)  #: controller step + limit
    tick_ticks: list[int] = field(default_factory=list)  #: whole tick (CRC in .. answer sealed), one sample late
    flags: list[int] = field(default_factory=list)


class FirmwareLink:
    """A controller whose step is one frame exchange with the firmware (the stepping protocol of risefly's).

    Parameters
    ----------
    session : Session
    sc : Scenario
    options : SimOptions
        The run's options (u_m is read from its input table as the engines read it).
    """

    def __init__(self, session: Session, sc: Scenario, options: Any) -> None:
        self.session = session
        self.name = sc.controller.name
        self.m = sc.controller.m
        self.reads = sc.controller.reads
        self.reads_second_derivative = sc.controller.reads_second_derivative
        self.dt = options.dt
        self.per = options.rows_per_sample
        self.um_table = sc.reference.sample_inputs(options.input_times())
        lim = options.limits
        # the firmware clips to the scenario's saturation (its _limit, with anti-windup); inf: no limits
        self.u_max = np.full(self.m, math.inf) if lim is None else np.broadcast_to(lim.saturation, (self.m,)).copy()
        self.log = PilLog()
        self.state = None

    def gains(self) -> dict[str, Any]:
        """The exported controller's gains."""
        return {}

    def reset(self, dt: float) -> None:
        """The firmware initialised its controller at boot; only the sample time is checked."""
        if abs(dt - self.dt) > 1e-15:
            raise InputError("the PIL firmware runs at the scenario's dt")

    def step(self, t: float, y: np.ndarray, y_m: np.ndarray, **_: Any) -> np.ndarray:
        """Send y and u_m(t_k), return the firmware's applied command (safe output on its faults)."""
        k = int(round(t / self.dt))
        um = self.um_table[k * self.per]
        frame = self.session.exchange([*map(float, y), *map(float, um), *map(float, self.u_max)])
        if frame.kind != fr.COMMAND:
            raise PilError(f"the firmware answered sample {k} with a frame of type {frame.kind:#x}")
        if frame.flags & fr.FLAG_WATCHDOG:
            raise PilError(f"the firmware's watchdog fired at sample {k} (t = {t:g} s): no frame within its timeout")
        m = self.m
        v = np.array(frame.values)
        log = self.log
        log.y.append(np.array(y, dtype=float))
        log.u_m.append(np.array(um, dtype=float))
        log.u_app.append(v[:m])
        log.u_cmd.append(v[m : 2 * m])
        log.y_m.append(v[2 * m : 3 * m])
        log.ref_ticks.append(int(v[3 * m]))
        log.ctrl_ticks.append(int(v[3 * m + 1]))
        if k > 0:
            log.tick_ticks.append(frame.aux)
        log.flags.append(frame.flags)
        return v[:m].copy()


def check_suitable(sc: Scenario) -> None:
    """Raise :class:`InputError` where the scenario cannot run PIL (one line with the fix)."""
    from risefly.export.binding import compiler
    from risefly.export.layout import exportable

    reason = exportable(sc.controller)
    if reason is not None:
        raise InputError(f"{reason}; PIL runs the exported C")
    m, nu = sc.plant.m, sc.reference.B_m.shape[1]
    if 2 * m + nu > fr.MAX_VALUES or 3 * m + 4 > fr.MAX_VALUES:
        raise InputError(
            f"plant {sc.plant.name} has {m} channels and {nu} reference inputs: a PIL frame carries at most "
            f"{fr.MAX_VALUES} values (2 m + n_u and 3 m + 4); use a plant with at most 9 channels"
        )
    if sc.options.disturbance is not None:
        raise InputError("the PIL run has no additive disturbance input; remove [disturbance] from the scenario")
    if compiler() is None:
        raise InputError("no host C compiler for the replay check: install one (apt-get install gcc) or set CC")


@dataclass
class PilRun:
    """What :func:`run_pil` measured."""

    scenario: Scenario
    options: Any
    firmware: Firmware
    record: Any  #: the SimulationRecord of the PIL run (host plant, firmware commands)
    log: PilLog
    stats: dict[str, float]
    wall_s: float


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    # SIGTERM ends the run like Ctrl-C: through the finally blocks that stop QEMU
    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_pil(
    sc: Scenario, precision: str = "double", duration: float | None = None, watchdog_ms: int = WATCHDOG_MS
) -> PilRun:
    """Run ``sc`` with its controller on the emulated M4, in lockstep with the host's plant.

    Parameters
    ----------
    sc : Scenario
    precision : {"double", "float"}
    duration : float, optional
        Emulated flight time [s] (default: the scenario's horizon).
    watchdog_ms : int
        The firmware watchdog's timeout.

    Returns
    -------
    PilRun

    Raises
    ------
    InputError
        No QEMU, no cross compiler, a controller that is not exportable, an unsuitable scenario.
    PilError, QemuExitedError
        Faults at run time (exit code 1); QEMU is stopped on every path.
    """
    from risefly.engine import simulate_python

    check_suitable(sc)
    qemu_binary()
    opt = sc.options if duration is None else replace(sc.options, horizon=float(duration))
    opt = replace(opt, record=True, record_every=1)
    fw = build_firmware(sc, precision, watchdog_ms)
    t0 = time.perf_counter()
    with _sigterm_as_interrupt(), Session(fw) as session:
        real, m, nu = (int(v) for v in session.hello.values[:3])
        if (real, m, nu) != ({"double": 8, "float": 4}[precision], sc.plant.m, sc.reference.B_m.shape[1]):
            raise PilError(f"the firmware's hello frame does not match the export (real {real} B, m {m}, n_u {nu})")
        link = FirmwareLink(session, sc, opt)
        rec = simulate_python(sc.plant, link, sc.reference, sc.x0, opt)  # type: ignore[arg-type]
        stats = session.stats()
    link.log.tick_ticks.append(int(stats["last_tick_ticks"]))  # the last sample's whole tick
    return PilRun(sc, opt, fw, rec, link.log, stats, time.perf_counter() - t0)
