"""One tick of ``risefly rig run``, compiled: decode -> check -> arm -> controller -> limit -> encode.

Everything between the read syscall and the write syscall is one call of :func:`rig_tick`, so a
tick costs one dispatch from Python instead of a Python decoder, a Python check loop, a 24-argument
controller call and a Python encoder (each of which comes back to cold caches after the loop's
sleep). The decoder and the encoder are the protocol's own (:func:`risefly.rig.protocol.feed_into`,
:func:`~risefly.rig.protocol.encode_into`), the controller sample is :func:`risefly.fdm.sample.flight_sample`,
the kernels of the simulations.

The state machine's data live in three arrays that :class:`TickArrays` lays out once, each
declared by a :class:`~risefly.controllers.layout.Layout` (the one place its fields are named):

- ``ist`` (int64, :data:`IST`): the loop's counters and state, the configuration's integers, the
  offsets of every vector in ``cfg`` and ``work`` and the wire positions; the compiled code reads
  field ``f`` at ``ist[I.f]``, :data:`I` being the layout's offsets as compile-time constants;
- ``cfg`` (float64, :data:`CFG`): the ``[rig]`` table's numbers in plant order;
- ``work`` (float64, :data:`WORK`): y, the commands, the reference model's state and the log row
  (:data:`ROW`, the log's record).

The controller (its parameters, state, limits and anti-windup offsets) and the reference model
come as :class:`~risefly.fdm.sample.Law` and :class:`~risefly.fdm.sample.RefModel`, the arrays as
:class:`Decoding` and :class:`Registers`; the loop calls the tick's specialisation, bound once
(:func:`risefly.jit.specialisation`), so the NamedTuples are not typed again on every tick.

A call runs the phases in ``ist[I.mode]``: ``READ`` (decode what arrived, check it, latch faults,
arm), ``WRITE`` (step the controller when armed, clip, rate-limit, encode the command, fill the log
row) or ``CATCHUP`` (one controller step holding the last measurement, for a skipped tick, and its
log row). A normal tick is ``READ | WRITE``; a late one is ``READ``, then one ``CATCHUP`` per skipped
tick, then ``WRITE``. The controller is stepped at one place of the function in every mode, so a
live tick, a catch-up step and ``risefly rig replay`` (which steps in ``CATCHUP`` mode) run the same
machine code and agree bit for bit. With ``EXTERNAL`` added (``rig run --backend c``) the host has
taken the sample with the exported C (:class:`risefly.export.binding.CFlightSample`) between a
``READ`` and a ``WRITE`` call, and the tick only counts it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from risefly.controllers.layout import Field, Layout
from risefly.fdm.sample import SampleBuffers, SampleInputs, flight_sample
from risefly.jit import kernel, loop
from risefly.rig.log import F_CATCHUP, F_NEW, F_STEPPED, STATES
from risefly.rig.protocol import (
    COMMAND,
    FLAG_ARMED,
    FLAG_WATCHDOG,
    D,
    M,
    encode_into,
    feed_into,
    frame_size,
)
from risefly.rig.registers import constant_starts, ordinals

#: states of the loop (``ist[I.state]``): their numbers in the log's ``state`` column
DISARMED, ARMED, FAULT = (STATES.index(name) for name in ("DISARMED", "ARMED", "FAULT"))
#: phases of a call (``ist[I.mode]``); EXTERNAL: the controller sample was taken outside (the exported
#: C of ``--backend c`` filled u_cmd, u_sat, y_m and x_m): count it, do not step
READ, WRITE, CATCHUP, EXTERNAL = 1, 2, 4, 8
#: faults (``ist[I.fault]``: the one latched by this call); the host formats their messages
(FAULT_RANGE, FAULT_WATCHDOG, FAULT_BAD_RUN, FAULT_SILENT, FAULT_NONFINITE, FAULT_DONE, FAULT_LINK,
 FAULT_OVERRUN, FAULT_SIGNAL, FAULT_LOG) = range(1, 11)  # fmt: skip

#: One record of the run log (:mod:`risefly.rig.log`): scalar columns, then one column per plant
#: output (``y``, ``y_m``: size ``m``) and per plant input (``u``, ``u_cmd``: size ``mu``).
ROW = Layout(
    "row",
    (
        Field("t_host_ns", doc="CLOCK_MONOTONIC at the tick's wake-up [ns] (the same clock as other processes')"),
        Field("t_dev_us", doc="device timestamp of the frame used (unwrapped), -1 if none yet"),
        Field("seq", doc="sequence number of that frame"),
        Field("tick", doc="tick index since the start (skipped ticks included)"),
        Field("state", doc="0 DISARMED, 1 ARMED, 2 FAULT/stopping"),
        Field("flags", doc="bit 0 controller stepped, bit 1 catch-up step of a skipped tick, bit 2 new frame"),
        Field("t_ctrl", doc="controller time [s] (0 at arming)"),
        Field("missed", doc="late ticks skipped so far"),
        Field("bad", doc="bad frames so far"),
        Field("lost", doc="lost frames so far"),
        Field("latency_ns", doc="read -> write of this tick (the host's to write, after the write)"),
        Field("period_err_ns", doc="wake-up minus deadline"),
        Field("y", "m", "measurement (plant units)"),
        Field("y_m", "m", "reference model output (nan when the controller was not stepped)"),
        Field("u", "mu", "command sent"),
        Field("u_cmd", "mu", "the controller's command (the safe one while not stepped)"),
    ),
    mutable=True,
)

#: ``cfg``: the ``[rig]`` table's numbers, in plant order (m outputs, mu inputs; nc wire commands)
CFG = Layout(
    "cfg",
    (
        Field("dt", doc="period [s]"),
        Field("m_scale", "m", "measurement scale (wire to plant units)"),
        Field("m_off", "m", "measurement offset"),
        Field("m_low", "m", "lowest valid measurement"),
        Field("m_high", "m", "highest valid measurement"),
        Field("rate_dt", "mu", "largest command change in one period"),
        Field("safe", "mu", "safe command"),
        Field("c_off", "nc", "command offset, wire order"),
        Field("c_scale", "nc", "command scale, wire order"),
    ),
    mutable=False,
)

#: ``work``: what one tick computes (y, the commands, the reference model's state, the log row)
WORK = Layout(
    "work",
    (
        Field("y", "m", "measurement (plant units)"),
        Field("u_out", "mu", "command sent (rate-limited, or safe)"),
        Field("u_prev", "mu", "command sent last tick"),
        Field("u_cmd", "mu", "the controller's command"),
        Field("u_sat", "mu", "that command clipped to the actuator range"),
        Field("ym", "m", "reference model output"),
        Field("e", "m", "tracking error"),
        Field("xm", "n", "reference model state"),
        Field("nxt", "n", "scratch of the reference model step"),
        Field("ref", "nref", "reference signals [x_m, x_m', x_m''] (0 or 3 n)"),
        Field("saved", "2*mu", "anti-windup scratch"),
        Field("wire_u", "nc", "command in device units, wire order"),
        Field("row", "width", "this tick's log record (ROW)"),
    ),
    mutable=True,
)

#: ``ist``: state and counters (in and out), per-call inputs, outputs, configuration, the offsets
#: of the ``cfg`` and ``work`` vectors (one more than there are vectors), the wire positions
IST = Layout(
    "ist",
    (
        Field("mode", doc="phases of this call (READ | WRITE | CATCHUP | EXTERNAL)"),
        Field("state", doc="DISARMED, ARMED or FAULT"),
        Field("good", doc="ticks with a fresh valid frame while disarmed"),
        Field("silent", doc="ticks without a frame, in a row"),
        Field("garbage_mark", doc="the decoder's garbage bytes at the last frame"),
        Field("seq", doc="sequence number of the newest frame (-1: none yet)"),
        Field("t_dev", doc="its device timestamp [us] (-1: none yet)"),
        Field("cmd_seq", doc="sequence number of the next command frame"),
        Field("tick", doc="in: tick index since the start"),
        Field("arm_tick", doc="tick of arming"),
        Field("k_ctrl", doc="controller samples since arming"),
        Field("pending", doc="a frame decoded before the first tick waits in meta/vals"),
        Field("pre_link", doc="in: the link fault the host met reading (0: none)"),
        Field("pre_host", doc="in: the host's own fault (overrun, signal, log), latched after the frame's"),
        Field("wake_ns", doc="in: the tick's wake-up [ns]"),
        Field("t_us", doc="in: timestamp of the command frame [us]"),
        Field("missed", doc="in: late ticks skipped so far"),
        Field("perr", doc="in: wake-up minus deadline [ns]"),
        Field("fault", doc="out: the fault latched by this call (0: none)"),
        Field("bad_i", doc="out: the measurement out of its range"),
        Field("bad_run", doc="out: bad frames in a row"),
        Field("flags", doc="out: the log row's flags of this tick"),
        Field("armed_now", doc="out: this call armed"),
        Field("done_tick", doc="ticks from arming to the end of the run"),
        Field("arm_after", doc="ticks with a fresh valid frame that arm"),
        Field("silent_ticks", doc="ticks without a frame that fault"),
        Field("max_bad", doc="bad frames in a row that fault"),
        Field("fsize", doc="bytes of a measurement frame"),
        Field("m", doc="plant outputs", dim=True),
        Field("mu", doc="plant inputs", dim=True),
        Field("cfg", str(len(CFG.fields) + 1), "offsets of the cfg vectors, in CFG's order"),
        Field("work", str(len(WORK.fields) + 1), "offsets of the work vectors, in WORK's order"),
        Field("pos", "m+mu", "wire position of each plant output's measurement, then of each plant input's command"),
    ),
    mutable=True,
)


#: compile-time constants: where each ``ist`` field starts (``ist[I.state]``), and which entry of
#: the offsets tables ``ist[I.cfg:]`` and ``ist[I.work:]`` each ``cfg`` and ``work`` vector is
I = constant_starts(IST)  # noqa: E741 (the registers' one-letter name, as the controllers' P and S)
CV = ordinals(CFG)
WV = ordinals(WORK)
_row_at = ROW.index_function()


def log_columns(outputs: Sequence[str], inputs: Sequence[str]) -> tuple[str, ...]:
    """The log's column names for these plant outputs and inputs (``y.<output>``, ``u.<input>``, ...)."""
    channels = {"1": ("",), "m": tuple(f".{n}" for n in outputs), "mu": tuple(f".{n}" for n in inputs)}
    return tuple(f.name + c for f in ROW.fields for c in channels[f.size])


class Decoding(NamedTuple):
    """The decoder's arrays, as :func:`risefly.rig.protocol.feed_into` takes them."""

    buf: np.ndarray  #: byte buffer (``Decoder.buffer``)
    state: np.ndarray  #: state (:data:`~risefly.rig.protocol.DECODER`, ``Decoder.state``)
    meta: np.ndarray  #: one-row output: the newest frame's header fields (:data:`~risefly.rig.protocol.FRAME`)
    vals: np.ndarray  #: and its values


class Registers(NamedTuple):
    """The tick's own arrays (:class:`TickArrays`) and the command frame it encodes."""

    ist: np.ndarray  #: :data:`IST`
    cfg: np.ndarray  #: :data:`CFG`
    work: np.ndarray  #: :data:`WORK`
    wire: np.ndarray  #: the command frame (bytes)


@kernel
def _vec(a, ist, first, k):
    """Vector ``k`` of ``a`` whose offsets table starts at ``ist[first]``."""
    return a[ist[first + k] : ist[first + k + 1]]


@kernel
def _fault(ist, code):
    if ist[I.state] != FAULT:
        ist[I.state] = FAULT
        ist[I.fault] = code


@kernel
def _fill_row(row, ist, ds, work, flags, dt):
    """The log record of this tick (its latency is the host's to write, after the write)."""
    m, mu = ist[I.m], ist[I.mu]
    y, u_out = _vec(work, ist, I.work, WV.y), _vec(work, ist, I.work, WV.u_out)
    u_cmd, ym = _vec(work, ist, I.work, WV.u_cmd), _vec(work, ist, I.work, WV.ym)
    stepped = flags & F_STEPPED
    r = _row_at(row, m, mu)
    row[r.t_host_ns] = ist[I.wake_ns]
    row[r.t_dev_us] = ist[I.t_dev]
    row[r.seq] = ist[I.seq]
    row[r.tick] = ist[I.tick]
    row[r.state] = ist[I.state]
    row[r.flags] = flags
    row[r.t_ctrl] = (ist[I.k_ctrl] - 1) * dt if stepped else math.nan
    row[r.missed] = ist[I.missed]
    row[r.bad] = ds[D.bad_crc] + ds[D.bad_header]
    row[r.lost] = ds[D.lost]
    row[r.latency_ns] = 0.0
    row[r.period_err_ns] = 0 if flags & F_CATCHUP else ist[I.perr]
    for i in range(m):
        row[r.y + i] = y[i]
        row[r.y_m + i] = ym[i] if stepped else math.nan
    for i in range(mu):
        row[r.u + i] = u_out[i]
        row[r.u_cmd + i] = u_cmd[i]


@loop
def rig_tick(tag, data, dec, regs, law, model, um):  # noqa: C901
    """The phases ``ist[I.mode]`` of one tick (module docstring); allocation-free.

    ``tag`` is the controller's compile-time tag (:func:`risefly.controllers.dispatch.kind_tag`: one
    specialisation per controller, as every closed loop); ``data`` are the bytes read this tick;
    ``dec`` the decoder's arrays (:class:`Decoding`), whose one-row output is the newest frame;
    ``regs`` the tick's arrays (:class:`Registers`; ``regs.wire`` receives the command frame);
    ``law`` and ``model`` the controller and the reference model (:class:`risefly.fdm.sample.Law`,
    :class:`~risefly.fdm.sample.RefModel`) and ``um`` the reference inputs on the tick grid.
    """
    ist, cfg, work, wire = regs.ist, regs.cfg, regs.work, regs.wire
    ds, meta, vals = dec.state, dec.meta, dec.vals
    mode = ist[I.mode]
    m, mu = ist[I.m], ist[I.mu]
    dt = cfg[ist[I.cfg + CV.dt]]
    y = _vec(work, ist, I.work, WV.y)
    u_out, u_prev = _vec(work, ist, I.work, WV.u_out), _vec(work, ist, I.work, WV.u_prev)
    u_cmd, u_sat = _vec(work, ist, I.work, WV.u_cmd), _vec(work, ist, I.work, WV.u_sat)
    safe = _vec(cfg, ist, I.cfg, CV.safe)
    row = _vec(work, ist, I.work, WV.row)
    ist[I.fault] = 0
    ist[I.armed_now] = 0
    flags = ist[I.flags] if mode & WRITE and not mode & READ else 0
    if mode & READ:
        if ist[I.pre_link]:
            _fault(ist, ist[I.pre_link])
        count, _ = feed_into(data, 0, dec.buf, ds, meta, vals)
        if count or ist[I.pending]:
            ist[I.pending] = 0
            ist[I.silent] = 0
            ist[I.garbage_mark] = ds[D.garbage]
            ist[I.seq] = meta[0, M.seq]
            ist[I.t_dev] = meta[0, M.t_us]
            flags |= F_NEW
            scale, off = _vec(cfg, ist, I.cfg, CV.m_scale), _vec(cfg, ist, I.cfg, CV.m_off)
            low, high = _vec(cfg, ist, I.cfg, CV.m_low), _vec(cfg, ist, I.cfg, CV.m_high)
            bad = -1
            for i in range(m):
                v = scale[i] * vals[0, ist[I.pos + i]] + off[i]
                y[i] = v
                if not (low[i] <= v <= high[i] and math.isfinite(v)):
                    bad = i
            if bad >= 0:
                ist[I.bad_i] = bad
                if ist[I.state] == ARMED:
                    _fault(ist, FAULT_RANGE)
                ist[I.good] = 0
            elif ist[I.state] == DISARMED:
                ist[I.good] += 1  # ticks with a fresh valid frame: a burst of buffered frames is one
            if ist[I.state] == ARMED and meta[0, M.flags] & FLAG_WATCHDOG:
                _fault(ist, FAULT_WATCHDOG)
        else:
            ist[I.silent] += 1
        bad_run = ds[D.bad_in_row] + (ds[D.garbage] - ist[I.garbage_mark]) // ist[I.fsize]
        ist[I.bad_run] = bad_run
        if bad_run >= ist[I.max_bad]:
            _fault(ist, FAULT_BAD_RUN)
        if ist[I.silent] >= ist[I.silent_ticks]:
            _fault(ist, FAULT_SILENT)
        if ist[I.pre_host]:
            _fault(ist, ist[I.pre_host])
        if ist[I.state] == DISARMED and ist[I.good] >= ist[I.arm_after]:
            ist[I.state] = ARMED
            ist[I.arm_tick] = ist[I.tick]
            ist[I.k_ctrl] = 0
            ist[I.armed_now] = 1
    # ---- the controller: one call site for every mode (the same code for live, catch-up, replay)
    if mode & CATCHUP or (mode & WRITE and ist[I.state] == ARMED):
        k = min(ist[I.k_ctrl], um.shape[0] - 1)
        if not mode & EXTERNAL:
            ref = _vec(work, ist, I.work, WV.ref)
            inputs = SampleInputs(t=k * dt, dt=dt, y=y, um=um[k], um_prev=um[k - 1] if k else um[0], xv=ref)
            out = SampleBuffers(
                xm=_vec(work, ist, I.work, WV.xm), ref=ref, u=u_cmd, u_app=u_sat, ym=_vec(work, ist, I.work, WV.ym),
                e=_vec(work, ist, I.work, WV.e), nxt=_vec(work, ist, I.work, WV.nxt),
                saved=_vec(work, ist, I.work, WV.saved),
            )  # fmt: skip
            flight_sample(tag, law, model, inputs, out)
        ist[I.k_ctrl] += 1
        flags |= F_STEPPED
    if mode & CATCHUP:
        flags |= F_CATCHUP
        _fill_row(row, ist, ds, work, flags, dt)
        return
    if mode & WRITE:
        if ist[I.state] == ARMED:
            rate_dt = _vec(cfg, ist, I.cfg, CV.rate_dt)
            finite = True
            for i in range(mu):
                c = u_sat[i]
                if not math.isfinite(u_cmd[i]):
                    finite = False
                lo, hi = u_prev[i] - rate_dt[i], u_prev[i] + rate_dt[i]
                u_out[i] = lo if c < lo else hi if c > hi else c
            if not finite:
                _fault(ist, FAULT_NONFINITE)
            if ist[I.tick] - ist[I.arm_tick] >= ist[I.done_tick]:
                _fault(ist, FAULT_DONE)
        if ist[I.state] != ARMED:
            for i in range(mu):
                u_out[i] = safe[i]
            if not flags & F_STEPPED:  # a stepped tick keeps the controller's command in the log
                for i in range(mu):
                    u_cmd[i] = safe[i]
        wire_u = _vec(work, ist, I.work, WV.wire_u)
        c_off, c_scale = _vec(cfg, ist, I.cfg, CV.c_off), _vec(cfg, ist, I.cfg, CV.c_scale)
        for i in range(mu):
            u_prev[i] = u_out[i]
            j = ist[I.pos + m + i]
            wire_u[j] = (u_out[i] - c_off[j]) / c_scale[j]
        encode_into(wire, COMMAND, ist[I.cmd_seq], ist[I.t_us], wire_u, FLAG_ARMED if ist[I.state] == ARMED else 0)
        ist[I.cmd_seq] += 1
        _fill_row(row, ist, ds, work, flags, dt)
    ist[I.flags] = flags


@kernel
def _copy_flat(dst, src):
    """Copy ``src`` into ``dst``, C-contiguous arrays of one shape (a loop: ``dst[:] = src`` compiled for 4 s)."""
    d = dst.reshape(dst.size)
    s = src.reshape(src.size)
    for i in range(d.size):
        d[i] = s[i]


@loop
def copy_for_rehearsal(real, shadow):
    """Copy the eight arrays :func:`rig_tick` writes into their shadows; the shadow ``ist`` in ``READ | WRITE``.

    ``real`` and ``shadow`` are (decoder buffer, decoder state, meta, vals, ist, work, wire,
    controller state), as :func:`rehearsed_arrays` gives them. One compiled call for the copies
    of a rehearsal (:meth:`risefly.rig.loop.RigLoop.rehearse`), typed by plain arrays so that it
    compiles in a fraction of a second for every law.
    """
    _copy_flat(shadow[0], real[0])
    _copy_flat(shadow[1], real[1])
    _copy_flat(shadow[2], real[2])
    _copy_flat(shadow[3], real[3])
    _copy_flat(shadow[4], real[4])
    _copy_flat(shadow[5], real[5])
    _copy_flat(shadow[6], real[6])
    _copy_flat(shadow[7], real[7])
    shadow[4][I.mode] = READ | WRITE


def rehearsed_arrays(dec: Decoding, regs: Registers, law: Any) -> tuple[np.ndarray, ...]:
    """The arrays :func:`rig_tick` writes, in :func:`copy_for_rehearsal`'s order (the one list of them)."""
    return (*dec, regs.ist, regs.work, regs.wire, law.state)


class TickArrays:
    """The arrays of :func:`rig_tick` for one loop, laid out once, with named views of them.

    Parameters
    ----------
    dims : dict of str to int
        The sizes of :data:`WORK` and :data:`CFG`: ``m``, ``mu``, ``nc`` (plant outputs, plant
        inputs, wire command channels), ``n``, ``nref`` (reference-model states, length of the
        reference buffer: 0 or 3 n) and ``width`` (log columns).
    cfg : dict of str to array_like
        Every field of :data:`CFG` (``dt`` a scalar).
    ints : dict of str to int
        Configuration fields of :data:`IST` (``done_tick``, ``arm_after``, ...) by name.
    meas_pos, cmd_pos : sequence of int
        Wire position of each plant output's measurement and of each plant input's command.

    Attributes
    ----------
    ist, cfg, work, wire : ndarray
        The arrays (``wire``: the command frame).
    views : NamedTuple
        Every :data:`WORK` vector by name (``views.y``, ``views.row``, ...).
    registers : Registers
        The arrays as :func:`rig_tick` takes them.
    """

    def __init__(self, dims: Mapping[str, int], cfg: Mapping[str, Any], ints: Mapping[str, int],
                 meas_pos: Sequence[int], cmd_pos: Sequence[int]) -> None:  # fmt: skip
        m, mu = dims["m"], dims["mu"]
        ist_slices = IST.slices({"m": m, "mu": mu})
        self.ist = ist = np.zeros(IST.size({"m": m, "mu": mu}), dtype=np.int64)
        ist[I.m], ist[I.mu] = m, mu
        for name, value in ints.items():
            ist[ist_slices[name]] = value
        ist[I.pos : I.pos + m] = meas_pos
        ist[I.pos + m : I.pos + m + mu] = cmd_pos
        self.cfg = CFG.pack(dims, cfg)
        self.work = np.zeros(WORK.size(dims))
        for table, layout in ((I.cfg, CFG), (I.work, WORK)):
            bounds = layout.slices(dims).values()
            ist[table : table + len(layout.fields) + 1] = [0, *(s.stop for s in bounds)]
        self.views = WORK.unpack(self.work, dims)
        self.wire = np.zeros(frame_size(dims["nc"]), dtype=np.uint8)
        self.registers = Registers(ist=self.ist, cfg=self.cfg, work=self.work, wire=self.wire)
