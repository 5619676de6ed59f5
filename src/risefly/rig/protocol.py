"""The risefly rig wire protocol: binary frames, CRC-16/MCRF4XX, a streaming decoder.

One frame (little-endian, ``16 + 4 n`` bytes; the spec is ``docs/rig_protocol.md``)::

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
import struct
from dataclasses import dataclass
from typing import NamedTuple

MAGIC = b"\xa5\x5a"
VERSION = 1
MEASUREMENT = 1
COMMAND = 2
HEADER_SIZE = 14
CRC_SIZE = 2
MAX_VALUES = 32

#: measurement flags
FLAG_DEVICE_ARMED = 0x01  # the device applies the host's commands
FLAG_WATCHDOG = 0x02  # the device's own watchdog fired: outputs at the safe command, latched
FLAG_LOCKSTEP = 0x04  # the device waits for a command after each measurement
#: command flags
FLAG_ARMED = 0x01  # the host asks the device to apply u (0: apply the safe command)

_HEAD = struct.Struct("<2sBBBBII")
_F32_MAX = 3.4028234663852886e38


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_TABLE = _crc_table()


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
    table = _TABLE
    for b in data:
        crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
    return crc


def frame_size(n: int) -> int:
    """Bytes of a frame carrying ``n`` float32 values."""
    return HEADER_SIZE + 4 * n + CRC_SIZE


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
    body = _HEAD.pack(MAGIC, VERSION, kind, n, flags & 0xFF, seq & 0xFFFFFFFF, t_us & 0xFFFFFFFF)
    try:
        body += struct.pack(f"<{n}f", *values)
    except OverflowError:  # beyond float32: +-inf, as a float32 conversion on a device gives
        body += struct.pack(f"<{n}f", *(math.copysign(math.inf, v) if abs(v) > _F32_MAX else v for v in values))
    return body + struct.pack("<H", crc16_mcrf4xx(memoryview(body)[2:]))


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


class Decoder:
    """Streaming frame decoder: feed it any bytes, take frames out.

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

    def __init__(self, kind: int | None = None, n_values: int | None = None, restart_window: int = 1000) -> None:
        self.kind = kind
        self.n_values = n_values
        self.restart_window = restart_window
        self.stats = LinkStats()
        self._buf = bytearray()
        self._last_seq: int | None = None
        self._t_last = 0
        self._t_high = 0
        #: consecutive bad frames since the last valid one (the host's "bad frames in a row")
        self.bad_in_row = 0

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Append ``data`` and return the complete valid frames it finishes, oldest first."""
        self._buf += data
        out: list[Frame] = []
        while True:
            frame = self._next()
            if frame is None:
                return out
            out.append(frame)

    def _next(self) -> Frame | None:  # noqa: C901 (one pass of the byte-level state machine)
        buf = self._buf
        stats = self.stats
        while True:
            i = buf.find(MAGIC)
            if i < 0:
                keep = 1 if buf[-1:] == MAGIC[:1] else 0
                stats.garbage_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                return None
            if i:
                stats.garbage_bytes += i
                del buf[:i]
            if len(buf) < 5:
                return None
            version, kind, n = buf[2], buf[3], buf[4]
            if (
                version != VERSION
                or kind not in (MEASUREMENT, COMMAND)
                or n > MAX_VALUES
                or (self.kind is not None and kind != self.kind)
                or (self.n_values is not None and n != self.n_values)
            ):
                stats.bad_header += 1
                self.bad_in_row += 1
                del buf[:1]
                continue
            size = HEADER_SIZE + 4 * n + CRC_SIZE
            if len(buf) < size:
                return None
            crc = buf[size - 2] | (buf[size - 1] << 8)
            if crc16_mcrf4xx(memoryview(buf)[2 : size - 2]) != crc:
                stats.bad_crc += 1
                self.bad_in_row += 1
                del buf[:1]
                continue
            _, _, _, _, flags, seq, t32 = _HEAD.unpack_from(buf)
            values = struct.unpack_from(f"<{n}f", buf, HEADER_SIZE)
            del buf[:size]
            self.bad_in_row = 0
            if self._last_seq is not None:
                gap = (seq - self._last_seq) & 0xFFFFFFFF
                if gap == 0 or gap >= 0x80000000:
                    behind = (self._last_seq - seq) & 0xFFFFFFFF
                    if gap == 0 or behind <= self.restart_window:
                        stats.duplicate += 1
                        continue
                    stats.restarts += 1
                    self._t_high, self._t_last = 0, t32
                else:
                    stats.lost += gap - 1
            self._last_seq = seq
            if t32 < self._t_last and self._t_last - t32 > 0x80000000:
                self._t_high += 1 << 32  # the 32-bit microsecond clock wrapped
            self._t_last = t32
            stats.frames += 1
            return Frame(kind, flags, seq, self._t_high + t32, values)
