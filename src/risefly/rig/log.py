"""Crash-safe run log of ``risefly rig run``: fixed-size binary records, flushed from a thread.

File layout: the 8 bytes ``RFRIGLG1``, a u32 header length, a JSON header (scenario data,
controller, rate, channel names, column names), then records of ``8 * width`` bytes (float64,
little-endian) appended in tick order; a record's columns are declared by the layout
:data:`risefly.rig.tick.ROW` (the compiled tick fills it) and named in the header. There is no
footer and nothing is ever rewritten, so a kill at any moment leaves a file whose whole records
read back: a torn last record is dropped.

The loop writes each record into an in-memory ring; :class:`LogWriter`'s thread appends the new
records to the file, then ``fsync``s, every ``flush_s`` (50 ms by default, at most 100 ms apart),
outside the loop's read -> write path. A write error (a full disk) is kept and reported to the
loop, which stops safely. After the run, ``risefly rig run`` converts the log to Parquet (and CSV)
in a process of its own (:func:`convert_in_child`).
"""

from __future__ import annotations

import json
import os
import struct
import threading
from pathlib import Path
from typing import Any

import numpy as np

from risefly.errors import InputError

MAGIC = b"RFRIGLG1"
#: the ``state`` column's values, by number
STATES = ("DISARMED", "ARMED", "FAULT")
#: bits of the ``flags`` column
F_STEPPED, F_CATCHUP, F_NEW = 1, 2, 4


class LogWriter:
    """Ring buffer in memory plus a thread that appends it to ``path`` and fsyncs.

    Parameters
    ----------
    path : str or Path
    header : dict
        JSON-ready metadata; ``columns`` is added.
    width : int
        float64 values per record.
    capacity : int
        Ring size in records (the thread must keep up within it).
    flush_s : float
        Flush period [s].
    """

    def __init__(self, path: str | Path, header: dict[str, Any], width: int, capacity: int = 1 << 15, flush_s=0.05):
        self.path = Path(path)
        self.width = width
        self.ring = np.zeros((capacity, width))
        self.capacity = capacity
        self.head = 0  # records written into the ring by the loop (monotonic count)
        self.flushed = 0  # records on disk and fsynced
        self.error: str | None = None
        self.flush_s = flush_s
        try:
            self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise InputError(f"cannot write the log {self.path}: {exc.strerror}") from None
        blob = json.dumps(header).encode()
        self._write(MAGIC + struct.pack("<I", len(blob)) + blob)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rig-log", daemon=True)
        self._thread.start()

    def _write(self, data: bytes) -> None:
        try:
            view = memoryview(data)
            while view:
                n = os.write(self.fd, view)
                view = view[n:]
            os.fsync(self.fd)
        except OSError as exc:
            if self.error is None:
                self.error = f"log {self.path}: {exc.strerror}"

    def _flush_once(self) -> None:
        head = self.head
        if head - self.flushed > self.capacity:
            self.error = self.error or f"log {self.path}: the writer fell more than {self.capacity} records behind"
            return
        if head == self.flushed or self.error:
            return
        idx = np.arange(self.flushed, head) % self.capacity
        self._write(self.ring[idx].astype("<f8").tobytes())
        self.flushed = head

    def _run(self) -> None:
        while not self._stop.wait(self.flush_s):
            self._flush_once()

    def close(self) -> None:
        """Flush what is left and close the file."""
        self._stop.set()
        self._thread.join()
        self._flush_once()
        os.close(self.fd)


def read_log(path: str | Path) -> tuple[dict[str, Any], np.ndarray]:
    """Read a log: its header and its whole records, shape (N, width); a torn tail is dropped.

    Raises
    ------
    InputError
        Not a risefly rig log, or its header is incomplete.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path} is not a log file")
    try:
        with path.open("rb") as fh:
            head = fh.read(12)
            if head[:8] != MAGIC or len(head) < 12:
                raise InputError(f"{path} is not a risefly rig log (no {MAGIC.decode()} header)")
            (n,) = struct.unpack_from("<I", head, 8)
            blob = fh.read(n)
            size = os.fstat(fh.fileno()).st_size
    except OSError as exc:
        raise InputError(f"cannot read the log {path}: {exc.strerror}") from None
    try:
        header = json.loads(blob)
    except ValueError:
        raise InputError(f"{path}: the log header is incomplete (killed while starting?)") from None
    width = len(header["columns"])
    count = max(size - 12 - n, 0) // (8 * width)
    # one copy of the records in memory (not the file's bytes and then an array of them)
    data = np.fromfile(path, dtype="<f8", count=count * width, offset=12 + n).reshape(count, width)
    return header, data


def to_frame(header: dict[str, Any], data: np.ndarray) -> Any:
    """The log as a pandas DataFrame (integer columns as int64, state as its name)."""
    import pandas as pd

    df = pd.DataFrame(data, columns=header["columns"])
    for c in ("t_host_ns", "t_dev_us", "seq", "tick", "flags", "missed", "bad", "lost", "latency_ns", "period_err_ns"):
        df[c] = df[c].astype("int64")
    df["state"] = pd.Categorical.from_codes(df["state"].astype(int), categories=list(STATES))
    df.insert(0, "t", (df["t_host_ns"] - df["t_host_ns"].iloc[0]) * 1e-9 if len(df) else 0.0)  # s, PlotJuggler
    return df


def convert(path: str | Path, fmt: str = "parquet") -> Path:
    """Write the log beside itself as ``.parquet`` or ``.csv``; returns the new path."""
    if fmt not in ("parquet", "csv"):
        raise InputError(f"unknown log format {fmt!r}: parquet or csv")
    header, data = read_log(path)
    df = to_frame(header, data)
    out = Path(path).with_suffix(f".{fmt}")
    if fmt == "parquet":
        df.to_parquet(out, index=False)
    else:
        df.to_csv(out, index=False)
    return out


_CONVERT = """
import os, sys
try:
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # the runner's SCHED_FIFO is inherited
except (OSError, AttributeError):
    pass
from risefly.errors import RiseflyError
from risefly.rig.log import convert
try:
    for fmt in sys.argv[2:]:
        print(convert(sys.argv[1], fmt), flush=True)
except RiseflyError as exc:
    sys.exit(f"{exc}")
"""


def convert_in_child(path: str | Path, fmts: tuple[str, ...] = ("parquet",)) -> list[Path]:
    """:func:`convert` to each of ``fmts`` in a fresh Python process; returns the new paths.

    ``risefly rig run`` converts this way: pandas and pyarrow then load in a process of their own, at
    normal priority, rather than on top of the memory the runner locked and faulted in for its loop
    (which stays resident after ``munlockall``).

    Raises
    ------
    InputError
        A bad format, or the conversion failed (the child's last stderr line).
    """
    import subprocess
    import sys

    for fmt in fmts:
        if fmt not in ("parquet", "csv"):
            raise InputError(f"unknown log format {fmt!r}: parquet or csv")
    package_root = str(Path(__file__).resolve().parents[2])  # this risefly, whatever the child's sys.path
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (package_root, os.environ.get("PYTHONPATH")))))
    proc = subprocess.run([sys.executable, "-c", _CONVERT, str(path), *fmts], capture_output=True, text=True,
                          env=env, check=False)  # fmt: skip
    if proc.returncode != 0:
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        raise InputError(f"converting the log {path}: {lines[-1] if lines else f'exit {proc.returncode}'}")
    return [Path(line) for line in proc.stdout.splitlines() if line.strip()]
