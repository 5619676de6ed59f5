"""The risefly rig wire protocol: binary frames, CRC-16/MCRF4XX, a streaming decoder.

One frame (little-endian, ``16 + 4 n`` bytes; the spec is ``docs/reference/rig-protocol.md``)::

    offset size field
    0      2    magic 0xA5 0x5A
    2      1    version (1)
    3      1    type: 1 = measurement (device -> host), 2 = command (host -> device)
    4      1    n, the number of float32 values in the payload (0..32)
    5      1    flags: measurement status bits / command bits (FLAG_*)
    6      4    u32 sequence number (per sender, +1 a frame, wraps)
    10     4    u32 sender timestamp [us] (wraps every 71.6 min; the decoder unwraps it)
    14     4 n  payload: n float32 (y in device units, or u in device units)
    14+4n  2    CRC-16/MCRF4XX of bytes 2 .. 14+4n-1 (the magic excluded, as MAVLink does)

The decoder never raises on bytes from the wire: it resynchronises on the magic, skipping one byte
after any frame that fails (bad version, type, length or CRC), so a valid frame that starts inside
a corrupted one is still found.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from risefly.controllers.layout import Field, Layout
from risefly.jit import kernel, loop
from risefly.rig.registers import constant_starts
from risefly.rig.transport import READ_MAX

MAGIC = b"\xa5\x5a"
VERSION = 1
MEASUREMENT = 1
COMMAND = 2
HEADER_SIZE = 14
CRC_SIZE = 2
MAX_VALUES = 32
#: bits on a serial line per byte (8N1: a start bit, eight data bits, a stop bit)
UART_BITS_PER_BYTE = 10
#: time units: the frames' timestamps are in microseconds, the loops' clocks in nanoseconds
NS_PER_S, NS_PER_US, US_PER_S = 1_000_000_000, 1_000, 1_000_000
S_PER_NS = 1e-9

#: measurement flags
FLAG_DEVICE_ARMED = 0x01  # the device applies the host's commands
FLAG_WATCHDOG = 0x02  # the device's own watchdog fired: outputs at the safe command, latched
FLAG_LOCKSTEP = 0x04  # the device waits for a command after each measurement
#: command flags
FLAG_ARMED = 0x01  # the host asks the device to apply u (0: apply the safe command)

_F32_MAX = 3.4028234663852886e38


def _crc_table() -> np.ndarray:
    table = np.zeros(256, dtype=np.int64)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table[byte] = crc
    return table


_TABLE = _crc_table()


@kernel
def crc_over(buf, start, stop, crc):
    """CRC-16/MCRF4XX of ``buf[start:stop]`` (uint8) continuing from ``crc`` (compiled, inlined)."""
    for i in range(start, stop):
        crc = (crc >> 8) ^ _TABLE[(crc ^ buf[i]) & 0xFF]
    return crc


@loop
def _crc_entry(buf, crc):
    return crc_over(buf, 0, buf.shape[0], crc)


def crc16_mcrf4xx(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX (reflected polynomial 0x1021, init 0xFFFF, no final xor), as MAVLink's X.25.

    Parameters
    ----------
    data : bytes-like
    crc : int
        Running value (0xFFFF to start).

    Returns
    -------
    int
        The 16-bit CRC; ``crc16_mcrf4xx(b"123456789") == 0x6F91``.
    """
    return int(_crc_entry(np.frombuffer(bytes(data), dtype=np.uint8), crc))


def frame_size(n: int) -> int:
    """Bytes of a frame carrying ``n`` float32 values."""
    return HEADER_SIZE + 4 * n + CRC_SIZE


@kernel
def _u32(buf, pos):
    out = np.int64(0)
    for b in range(4):
        out |= np.int64(buf[pos + b]) << (8 * b)
    return out


@kernel
def encode_into(out, kind, seq, t_us, values, flags):
    """Write one frame carrying ``values`` (float64, sent as float32) into ``out[:size]``; returns size.

    Compiled and inlined: the one encoder, used by :func:`encode` and by the rig loop's compiled tick.
    A value beyond float32's range goes out as +-inf (what a float32 conversion on a device gives).
    """
    n = values.shape[0]
    out[0] = 0xA5
    out[1] = 0x5A
    out[2] = VERSION
    out[3] = kind
    out[4] = n
    out[5] = flags & 0xFF
    s = seq & 0xFFFFFFFF
    t = t_us & 0xFFFFFFFF
    for b in range(4):
        out[6 + b] = (s >> (8 * b)) & 0xFF
        out[10 + b] = (t >> (8 * b)) & 0xFF
    for i in range(n):
        v = values[i]
        if abs(v) > _F32_MAX:
            v = math.copysign(math.inf, v)
        p = HEADER_SIZE + 4 * i
        out[p : p + 4].view(np.float32)[0] = np.float32(v)
    end = HEADER_SIZE + 4 * n
    crc = crc_over(out, 2, end, 0xFFFF)
    out[end] = crc & 0xFF
    out[end + 1] = crc >> 8
    return end + CRC_SIZE


@loop
def _encode_entry(out, kind, seq, t_us, values, flags):
    return encode_into(out, kind, seq, t_us, values, flags)


def encode(kind: int, seq: int, t_us: int, values: tuple[float, ...] | list[float], flags: int = 0) -> bytes:
    """Encode one frame.

    Parameters
    ----------
    kind : int
        :data:`MEASUREMENT` or :data:`COMMAND`.
    seq : int
        Sequence number (taken modulo 2**32).
    t_us : int
        Sender timestamp [us] (taken modulo 2**32).
    values : sequence of float
        Payload, sent as float32 (NaN and Inf pass unchanged: the receiver judges them).
    flags : int
        Status or command bits.

    Returns
    -------
    bytes
    """
    n = len(values)
    if not 0 <= n <= MAX_VALUES:
        raise ValueError(f"a frame carries 0..{MAX_VALUES} values, got {n}")
    out = np.empty(frame_size(n), dtype=np.uint8)
    vals = np.asarray(values, dtype=np.float64).reshape(n)
    _encode_entry(out, kind, seq & 0xFFFFFFFF, t_us & 0xFFFFFFFF, vals, flags & 0xFF)
    return out.tobytes()


class Frame(NamedTuple):
    """One decoded frame (a named tuple: cheap to build in the loop).

    Attributes
    ----------
    kind : int
    flags : int
    seq : int
    t_us : int
        The sender's timestamp, unwrapped to 64 bits by the decoder.
    values : tuple of float
    """

    kind: int
    flags: int
    seq: int
    t_us: int
    values: tuple[float, ...]


@dataclass
class LinkStats:
    """Counters of a decoder (cumulative).

    Attributes
    ----------
    frames : int
        Valid frames delivered.
    lost : int
        Frames missing between consecutive sequence numbers.
    duplicate : int
        Frames with a sequence number already seen (or older): dropped.
    restarts : int
        Sequence jumps far backwards (the sender restarted): accepted.
    bad_crc : int
        Frames with a plausible header whose CRC failed.
    bad_header : int
        Magic followed by an unknown version, type or length.
    garbage_bytes : int
        Bytes skipped while searching for the magic.
    """

    frames: int = 0
    lost: int = 0
    duplicate: int = 0
    restarts: int = 0
    bad_crc: int = 0
    bad_header: int = 0
    garbage_bytes: int = 0

    @property
    def bad(self) -> int:
        """Bad frames (CRC or header)."""
        return self.bad_crc + self.bad_header


#: A decoder's state, an int64 array shared by :class:`Decoder` and the rig loop's tick.
DECODER = Layout(
    "decoder",
    (
        Field("length", doc="bytes held in the buffer"),
        Field("has_seq", doc="a valid frame was seen (its sequence number is in last_seq)"),
        Field("last_seq", doc="sequence number of the last valid frame"),
        Field("t_last", doc="its 32-bit timestamp [us]"),
        Field("t_high", doc="the wraps of the 32-bit timestamp so far, times 2^32 [us]"),
        Field("bad_in_row", doc="bad frames since the last valid one"),
        Field("frames", doc="valid frames"),
        Field("lost", doc="frames missing from the sequence"),
        Field("duplicate", doc="frames repeated (or a little behind the last one)"),
        Field("restarts", doc="sender restarts (a sequence number far behind)"),
        Field("bad_crc", doc="frames with a bad CRC"),
        Field("bad_header", doc="frames with a bad version, type or length"),
        Field("garbage", doc="bytes outside any frame"),
        Field("kind", doc="the frame type accepted (0: both)"),
        Field("n_values", doc="the payload length accepted (-1: any)"),
        Field("window", doc="a sequence number further behind than this is a restart"),
    ),
    mutable=True,
)
#: Columns of a decoded frame's row in ``meta`` (its values go to the same row of ``vals``).
FRAME = Layout(
    "frame",
    (
        Field("kind", doc="MEASUREMENT or COMMAND"),
        Field("flags", doc="the frame's flags (FLAG_*)"),
        Field("seq", doc="sequence number"),
        Field("t_us", doc="sender timestamp, unwrapped [us]"),
        Field("n", doc="values in the payload"),
    ),
    mutable=True,
)
#: where each field lies, compile-time constants of the compiled decoder (``ds[D.garbage]``,
#: ``meta[r, M.seq]``), and the sizes of the arrays
D, M = constant_starts(DECODER), constant_starts(FRAME)
D_SIZE, M_SIZE = DECODER.size({}), FRAME.size({})


@kernel
def _scan(buf, ds, meta, vals, count):  # noqa: C901 (one pass of the byte-level state machine)
    """Decode the whole frames held in ``buf[:ds[D.length]]`` into rows ``count``.. of meta/vals.

    A one-row ``meta`` keeps only the newest frame (row 0 overwritten); otherwise scanning stops
    when the rows are full. The consumed bytes are dropped from ``buf``. Returns the new count.
    """
    have = ds[D.length]
    rows = meta.shape[0]
    pos = 0
    while rows == 1 or count < rows:
        i = pos
        while i + 1 < have and not (buf[i] == 0xA5 and buf[i + 1] == 0x5A):
            i += 1
        if i + 1 >= have:  # no magic: keep a last 0xA5, it may start one
            keep = 1 if have > pos and buf[have - 1] == 0xA5 else 0
            ds[D.garbage] += have - pos - keep
            pos = have - keep
            break
        ds[D.garbage] += i - pos
        pos = i
        if have - pos < 5:
            break
        version, kind, n = buf[pos + 2], np.int64(buf[pos + 3]), np.int64(buf[pos + 4])
        if (
            version != VERSION
            or (kind != MEASUREMENT and kind != COMMAND)
            or n > MAX_VALUES
            or (ds[D.kind] != 0 and kind != ds[D.kind])
            or (ds[D.n_values] >= 0 and n != ds[D.n_values])
        ):
            ds[D.bad_header] += 1
            ds[D.bad_in_row] += 1
            pos += 1
            continue
        size = HEADER_SIZE + 4 * n + CRC_SIZE
        if have - pos < size:
            break
        crc = np.int64(buf[pos + size - 2]) | np.int64(buf[pos + size - 1]) << 8
        if crc_over(buf, pos + 2, pos + size - 2, 0xFFFF) != crc:
            ds[D.bad_crc] += 1
            ds[D.bad_in_row] += 1
            pos += 1
            continue
        flags = np.int64(buf[pos + 5])
        seq = _u32(buf, pos + 6)
        t32 = _u32(buf, pos + 10)
        first = pos + HEADER_SIZE
        pos += size
        ds[D.bad_in_row] = 0
        if ds[D.has_seq]:
            gap = (seq - ds[D.last_seq]) & 0xFFFFFFFF
            if gap == 0 or gap >= 0x80000000:
                behind = (ds[D.last_seq] - seq) & 0xFFFFFFFF
                if gap == 0 or behind <= ds[D.window]:
                    ds[D.duplicate] += 1
                    continue
                ds[D.restarts] += 1  # far behind: the sender restarted
                ds[D.t_high] = 0
                ds[D.t_last] = t32
            else:
                ds[D.lost] += gap - 1
        ds[D.has_seq] = 1
        ds[D.last_seq] = seq
        if t32 < ds[D.t_last] and ds[D.t_last] - t32 > 0x80000000:
            ds[D.t_high] += 1 << 32  # the 32-bit microsecond clock wrapped
        ds[D.t_last] = t32
        ds[D.frames] += 1
        r = count if rows > 1 else 0
        meta[r, M.kind] = kind
        meta[r, M.flags] = flags
        meta[r, M.seq] = seq
        meta[r, M.t_us] = ds[D.t_high] + t32
        meta[r, M.n] = n
        for j in range(n):
            p = first + 4 * j
            vals[r, j] = buf[p : p + 4].view(np.float32)[0]
        count += 1
    rest = have - pos
    if pos:
        for j in range(rest):
            buf[j] = buf[pos + j]
    ds[D.length] = rest
    return count


@kernel
def feed_into(data, start, buf, ds, meta, vals):
    """Append ``data[start:]`` to the decoder's buffer and decode (compiled, inlined).

    The one decoder: :meth:`Decoder.feed` and the rig loop's compiled tick both call it. Returns
    (frames decoded, where in ``data`` it stopped: short of the end only when ``meta`` filled up).
    """
    count = 0
    rows = meta.shape[0]
    while True:
        have = ds[D.length]
        k = min(buf.shape[0] - have, len(data) - start)
        for j in range(k):
            buf[have + j] = data[start + j]
        ds[D.length] = have + k
        start += k
        count = _scan(buf, ds, meta, vals, count)
        if start >= len(data) or (rows > 1 and count >= rows):
            return count, start


@loop
def _feed_entry(data, start, buf, ds, meta, vals):
    return feed_into(data, start, buf, ds, meta, vals)


class Decoder:
    """Streaming frame decoder: feed it any bytes, take frames out.

    The byte-level work is compiled (:func:`feed_into`); its state lives in :attr:`state` (fields
    :data:`DECODER`) and :attr:`buffer`, which the rig loop's compiled tick reads and advances directly.

    Parameters
    ----------
    kind : int, optional
        Accept only this frame type (others count as bad headers).
    n_values : int, optional
        Accept only this payload length; a link whose channel count is known should give it, so a
        corrupted length byte cannot make the decoder wait for a long fake frame.
    restart_window : int
        A sequence number more than this far behind the last one is a sender restart, not a duplicate.
    """

    _ROWS = 64

    def __init__(self, kind: int | None = None, n_values: int | None = None, restart_window: int = 1000) -> None:
        self.state = np.zeros(D_SIZE, dtype=np.int64)
        self.state[D.kind] = kind or 0
        self.state[D.n_values] = -1 if n_values is None else n_values
        self.state[D.window] = restart_window
        # whole frames leave at once; what stays is less than one frame, so room never runs out
        self.buffer = np.zeros(4 * frame_size(MAX_VALUES) + READ_MAX, dtype=np.uint8)
        self._meta = np.zeros((self._ROWS, M_SIZE), dtype=np.int64)
        self._vals = np.zeros((self._ROWS, MAX_VALUES))

    @property
    def stats(self) -> LinkStats:
        """The counters so far (a snapshot)."""
        s = self.state
        return LinkStats(
            int(s[D.frames]), int(s[D.lost]), int(s[D.duplicate]), int(s[D.restarts]),
            int(s[D.bad_crc]), int(s[D.bad_header]), int(s[D.garbage]),
        )  # fmt: skip

    @property
    def bad_in_row(self) -> int:
        """Consecutive bad frames since the last valid one (the host's "bad frames in a row")."""
        return int(self.state[D.bad_in_row])

    def feed_newest(self, data: bytes, meta: np.ndarray, vals: np.ndarray) -> int:
        """Decode ``data`` keeping only the newest frame, in one-row ``meta`` / ``vals``; returns the count.

        What the rig loop's compiled tick does with each read (the same compiled decoder).
        """
        return _feed_entry(data, 0, self.buffer, self.state, meta, vals)[0]

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Append ``data`` and return the complete valid frames it finishes, oldest first."""
        data = bytes(data)
        out: list[Frame] = []
        start = 0
        while True:
            count, start = _feed_entry(data, start, self.buffer, self.state, self._meta, self._vals)
            for r in range(count):
                kind, flags, seq, t_us, n = self._meta[r].tolist()
                out.append(Frame(kind, flags, seq, t_us, tuple(self._vals[r, :n].tolist())))
            if count < self._ROWS:
                return out
