"""One tick of ``risefly rig run``, compiled: decode -> check -> arm -> controller -> limit -> encode.

Everything between the read syscall and the write syscall is one call of :func:`rig_tick`, so a
tick costs one dispatch from Python instead of a Python decoder, a Python check loop, a 24-argument
controller call and a Python encoder (each of which comes back to cold caches after the loop's
sleep). The decoder and the encoder are the protocol's own (:func:`risefly.rig.protocol.feed_into`,
:func:`~risefly.rig.protocol.encode_into`), the controller sample is :func:`risefly.fdm.sample.flight_sample`,
the kernels of the simulations.

The state machine's data live in three arrays that :class:`TickArrays` lays out once:

- ``ist`` (int64): the loop's counters and state (``I_*``), the configuration's integers and the
  offsets of every vector in ``cfg`` and ``work``;
- ``cfg`` (float64): the ``[rig]`` table's numbers in plant order (``C_*`` vectors);
- ``work`` (float64): y, the commands, the reference model's state and the log row (``W_*``).

A call runs the phases in ``ist[I_MODE]``: ``READ`` (decode what arrived, check it, latch faults,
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

import numpy as np

from risefly.fdm.sample import flight_sample
from risefly.jit import kernel, loop
from risefly.rig.log import BASE_COLUMNS, F_CATCHUP, F_NEW, F_STEPPED
from risefly.rig.protocol import (
    COMMAND,
    D_BAD_CRC,
    D_BAD_HEADER,
    D_BAD_IN_ROW,
    D_GARBAGE,
    D_LOST,
    FLAG_ARMED,
    FLAG_WATCHDOG,
    M_FLAGS,
    M_SEQ,
    M_T_US,
    encode_into,
    feed_into,
)

DISARMED, ARMED, FAULT = 0, 1, 2
#: phases of a call (``ist[I_MODE]``); EXTERNAL: the controller sample was taken outside (the exported
#: C of ``--backend c`` filled u_cmd, u_sat, y_m and x_m): count it, do not step
READ, WRITE, CATCHUP, EXTERNAL = 1, 2, 4, 8
#: faults (``ist[I_FAULT]``: the one latched by this call); the host formats their messages
(FAULT_RANGE, FAULT_WATCHDOG, FAULT_BAD_RUN, FAULT_SILENT, FAULT_NONFINITE, FAULT_DONE, FAULT_LINK,
 FAULT_OVERRUN, FAULT_SIGNAL, FAULT_LOG) = range(1, 11)  # fmt: skip

#: ``ist`` fields: state and counters (in and out), per-call inputs, outputs, configuration
(I_MODE, I_STATE, I_GOOD, I_SILENT, I_GARBAGE_MARK, I_SEQ, I_T_DEV, I_CMD_SEQ, I_TICK, I_ARM_TICK,
 I_K_CTRL, I_PENDING, I_PRE_LINK, I_PRE_HOST, I_WAKE_NS, I_T_US, I_MISSED, I_PERR,
 I_FAULT, I_BAD_I, I_BAD_RUN, I_FLAGS, I_ARMED_NOW,
 I_DONE_TICK, I_ARM_AFTER, I_SILENT_TICKS, I_MAX_BAD, I_FSIZE, I_M, I_MU, I_NC, I_NAW,
 I_AW, _I_AW1, _I_AW2) = range(35)  # fmt: skip
#: vectors of ``cfg``, in order (their offsets are ``ist[I_CFG + k]``)
CFG_VECTORS = ("dt", "m_scale", "m_off", "m_low", "m_high", "limits", "rate_dt", "safe", "c_off", "c_scale")
C_DT, C_M_SCALE, C_M_OFF, C_M_LOW, C_M_HIGH, C_LIMITS, C_RATE_DT, C_SAFE, C_C_OFF, C_C_SCALE = range(10)
#: vectors of ``work``, in order (their offsets are ``ist[I_WORK + k]``)
WORK_VECTORS = ("y", "u_out", "u_prev", "u_cmd", "u_sat", "ym", "e", "xm", "nxt", "ref", "saved", "wire_u", "row")
W_Y, W_U_OUT, W_U_PREV, W_U_CMD, W_U_SAT, W_YM, W_E, W_XM, W_NXT, W_REF, W_SAVED, W_WIRE_U, W_ROW = range(13)
I_CFG = _I_AW2 + 1  # offsets of the cfg vectors (one more than there are vectors)
I_WORK = I_CFG + len(CFG_VECTORS) + 1  # offsets of the work vectors
I_MEAS_POS = I_WORK + len(WORK_VECTORS) + 1  # then m measurement positions, then mu command positions
NB = len(BASE_COLUMNS)  # the log row's scalar columns, then y, y_m, u, u_cmd


@kernel
def _vec(a, ist, first, k):
    """Vector ``k`` of ``a`` whose offsets table starts at ``ist[first]``."""
    return a[ist[first + k] : ist[first + k + 1]]


@kernel
def _fault(ist, code):
    if ist[I_STATE] != FAULT:
        ist[I_STATE] = FAULT
        ist[I_FAULT] = code


@kernel
def _fill_row(row, ist, ds, work, flags, dt):
    """The log record of this tick (latency, in column 10, is the host's to write after the write)."""
    m, mu = ist[I_M], ist[I_MU]
    y, u_out = _vec(work, ist, I_WORK, W_Y), _vec(work, ist, I_WORK, W_U_OUT)
    u_cmd, ym = _vec(work, ist, I_WORK, W_U_CMD), _vec(work, ist, I_WORK, W_YM)
    stepped = flags & F_STEPPED
    row[0] = ist[I_WAKE_NS]
    row[1] = ist[I_T_DEV]
    row[2] = ist[I_SEQ]
    row[3] = ist[I_TICK]
    row[4] = ist[I_STATE]
    row[5] = flags
    row[6] = (ist[I_K_CTRL] - 1) * dt if stepped else math.nan
    row[7] = ist[I_MISSED]
    row[8] = ds[D_BAD_CRC] + ds[D_BAD_HEADER]
    row[9] = ds[D_LOST]
    row[10] = 0.0
    row[11] = 0 if flags & F_CATCHUP else ist[I_PERR]
    for i in range(m):
        row[NB + i] = y[i]
        row[NB + m + i] = ym[i] if stepped else math.nan
    for i in range(mu):
        row[NB + 2 * m + i] = u_out[i]
        row[NB + 2 * m + mu + i] = u_cmd[i]


@loop
def rig_tick(tag, data, buf, ds, meta, vals, ist, cfg, work, wire, params, state, um, Am, Bm, C, Ad, Bd):  # noqa: C901
    """The phases ``ist[I_MODE]`` of one tick (module docstring); allocation-free.

    ``tag`` is the controller's compile-time tag (:func:`risefly.controllers.dispatch.kind_tag`: one
    specialisation per controller, as every closed loop); ``data`` are the bytes read this tick;
    ``buf``, ``ds`` the decoder's buffer and state, ``meta``, ``vals`` its one-row output (the
    newest frame); ``wire`` receives the command frame; ``params``, ``state`` and ``um`` (the
    reference inputs on the tick grid) are the controller's and ``Am, Bm, C, Ad, Bd`` the reference
    model's, as in :func:`risefly.fdm.sample.flight_sample`.
    """
    mode = ist[I_MODE]
    m, mu = ist[I_M], ist[I_MU]
    dt = cfg[ist[I_CFG + C_DT]]
    y = _vec(work, ist, I_WORK, W_Y)
    u_out, u_prev = _vec(work, ist, I_WORK, W_U_OUT), _vec(work, ist, I_WORK, W_U_PREV)
    u_cmd, u_sat = _vec(work, ist, I_WORK, W_U_CMD), _vec(work, ist, I_WORK, W_U_SAT)
    safe = _vec(cfg, ist, I_CFG, C_SAFE)
    row = _vec(work, ist, I_WORK, W_ROW)
    ist[I_FAULT] = 0
    ist[I_ARMED_NOW] = 0
    flags = ist[I_FLAGS] if mode & WRITE and not mode & READ else 0
    if mode & READ:
        if ist[I_PRE_LINK]:
            _fault(ist, ist[I_PRE_LINK])
        count, _ = feed_into(data, 0, buf, ds, meta, vals)
        if count or ist[I_PENDING]:
            ist[I_PENDING] = 0
            ist[I_SILENT] = 0
            ist[I_GARBAGE_MARK] = ds[D_GARBAGE]
            ist[I_SEQ] = meta[0, M_SEQ]
            ist[I_T_DEV] = meta[0, M_T_US]
            flags |= F_NEW
            scale, off = _vec(cfg, ist, I_CFG, C_M_SCALE), _vec(cfg, ist, I_CFG, C_M_OFF)
            low, high = _vec(cfg, ist, I_CFG, C_M_LOW), _vec(cfg, ist, I_CFG, C_M_HIGH)
            bad = -1
            for i in range(m):
                v = scale[i] * vals[0, ist[I_MEAS_POS + i]] + off[i]
                y[i] = v
                if not (low[i] <= v <= high[i] and math.isfinite(v)):
                    bad = i
            if bad >= 0:
                ist[I_BAD_I] = bad
                if ist[I_STATE] == ARMED:
                    _fault(ist, FAULT_RANGE)
                ist[I_GOOD] = 0
            elif ist[I_STATE] == DISARMED:
                ist[I_GOOD] += 1  # ticks with a fresh valid frame: a burst of buffered frames is one
            if ist[I_STATE] == ARMED and meta[0, M_FLAGS] & FLAG_WATCHDOG:
                _fault(ist, FAULT_WATCHDOG)
        else:
            ist[I_SILENT] += 1
        bad_run = ds[D_BAD_IN_ROW] + (ds[D_GARBAGE] - ist[I_GARBAGE_MARK]) // ist[I_FSIZE]
        ist[I_BAD_RUN] = bad_run
        if bad_run >= ist[I_MAX_BAD]:
            _fault(ist, FAULT_BAD_RUN)
        if ist[I_SILENT] >= ist[I_SILENT_TICKS]:
            _fault(ist, FAULT_SILENT)
        if ist[I_PRE_HOST]:
            _fault(ist, ist[I_PRE_HOST])
        if ist[I_STATE] == DISARMED and ist[I_GOOD] >= ist[I_ARM_AFTER]:
            ist[I_STATE] = ARMED
            ist[I_ARM_TICK] = ist[I_TICK]
            ist[I_K_CTRL] = 0
            ist[I_ARMED_NOW] = 1
    # ---- the controller: one call site for every mode (the same code for live, catch-up, replay)
    if mode & CATCHUP or (mode & WRITE and ist[I_STATE] == ARMED):
        k = min(ist[I_K_CTRL], um.shape[0] - 1)
        if not mode & EXTERNAL:
            flight_sample(
                tag, params, state, k * dt, dt, y, _vec(work, ist, I_WORK, W_XM), um[k],
                um[k - 1] if k else um[0], Am, Bm, C, Ad, Bd, _vec(work, ist, I_WORK, W_REF),
                _vec(work, ist, I_WORK, W_REF), _vec(cfg, ist, I_CFG, C_LIMITS), ist[I_AW : I_AW + ist[I_NAW]],
                u_cmd, u_sat, _vec(work, ist, I_WORK, W_YM), _vec(work, ist, I_WORK, W_E),
                _vec(work, ist, I_WORK, W_NXT), _vec(work, ist, I_WORK, W_SAVED),
            )  # fmt: skip
        ist[I_K_CTRL] += 1
        flags |= F_STEPPED
    if mode & CATCHUP:
        flags |= F_CATCHUP
        _fill_row(row, ist, ds, work, flags, dt)
        return
    if mode & WRITE:
        if ist[I_STATE] == ARMED:
            rate_dt = _vec(cfg, ist, I_CFG, C_RATE_DT)
            finite = True
            for i in range(mu):
                c = u_sat[i]
                if not math.isfinite(u_cmd[i]):
                    finite = False
                lo, hi = u_prev[i] - rate_dt[i], u_prev[i] + rate_dt[i]
                u_out[i] = lo if c < lo else hi if c > hi else c
            if not finite:
                _fault(ist, FAULT_NONFINITE)
            if ist[I_TICK] - ist[I_ARM_TICK] >= ist[I_DONE_TICK]:
                _fault(ist, FAULT_DONE)
        if ist[I_STATE] != ARMED:
            for i in range(mu):
                u_out[i] = safe[i]
            if not flags & F_STEPPED:  # a stepped tick keeps the controller's command in the log
                for i in range(mu):
                    u_cmd[i] = safe[i]
        wire_u = _vec(work, ist, I_WORK, W_WIRE_U)
        c_off, c_scale = _vec(cfg, ist, I_CFG, C_C_OFF), _vec(cfg, ist, I_CFG, C_C_SCALE)
        for i in range(mu):
            u_prev[i] = u_out[i]
            j = ist[I_MEAS_POS + m + i]
            wire_u[j] = (u_out[i] - c_off[j]) / c_scale[j]
        encode_into(wire, COMMAND, ist[I_CMD_SEQ], ist[I_T_US], wire_u, FLAG_ARMED if ist[I_STATE] == ARMED else 0)
        ist[I_CMD_SEQ] += 1
        _fill_row(row, ist, ds, work, flags, dt)
    ist[I_FLAGS] = flags


class TickArrays:
    """The arrays of :func:`rig_tick` for one loop, laid out once, with named views of them.

    Parameters
    ----------
    m, mu, nc : int
        Plant outputs, plant inputs, wire command channels.
    n, n_ref : int
        Reference-model states; length of the reference buffer (0 or 3 n).
    cfg : dict of str to array_like
        Every vector of :data:`CFG_VECTORS` (``dt`` a scalar).
    ints : dict of int to int
        ``ist`` configuration fields (``I_DONE_TICK``, ``I_ARM_AFTER``, ...).
    meas_pos, cmd_pos : sequence of int
        Wire position of each plant output's measurement and of each plant input's command.
    anti_windup : ndarray
        :func:`risefly.fdm.sample.anti_windup_fields` of the controller (0 or 3 offsets).
    width : int
        Log columns.
    """

    def __init__(self, m, mu, nc, n, n_ref, cfg, ints, meas_pos, cmd_pos, anti_windup, width) -> None:
        sizes = {"y": m, "u_out": mu, "u_prev": mu, "u_cmd": mu, "u_sat": mu, "ym": m, "e": m, "xm": n,
                 "nxt": n, "ref": n_ref, "saved": 2 * mu, "wire_u": nc, "row": width}  # fmt: skip
        self.ist = np.zeros(I_MEAS_POS + m + mu, dtype=np.int64)
        ist = self.ist
        ist[I_M], ist[I_MU], ist[I_NC] = m, mu, nc
        for key, value in ints.items():
            ist[key] = value
        ist[I_NAW] = len(anti_windup)
        ist[I_AW : I_AW + len(anti_windup)] = anti_windup
        ist[I_MEAS_POS : I_MEAS_POS + m] = meas_pos
        ist[I_MEAS_POS + m : I_MEAS_POS + m + mu] = cmd_pos
        self.cfg = self._pack(cfg, {k: np.size(v) for k, v in cfg.items()}, CFG_VECTORS, I_CFG)
        self.work = self._pack({}, sizes, WORK_VECTORS, I_WORK)
        self.views = {name: self.work[ist[I_WORK + k] : ist[I_WORK + k + 1]] for k, name in enumerate(WORK_VECTORS)}

    def _pack(self, values, sizes, names, first):
        offsets = np.concatenate([[0], np.cumsum([sizes[k] for k in names])]).astype(np.int64)
        self.ist[first : first + len(names) + 1] = offsets
        out = np.zeros(int(offsets[-1]))
        for k, name in enumerate(names):
            if name in values:
                out[offsets[k] : offsets[k + 1]] = values[name]
        return out
