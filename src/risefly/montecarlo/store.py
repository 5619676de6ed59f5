"""Results that survive: one Parquet file per chunk, written atomically; a manifest; resume; progress.

A chunk's file appears only complete: it is written to a temporary name in the same directory,
flushed to disk, then renamed over its final name (``os.replace`` is atomic on POSIX), so a sweep
killed at any instant leaves whole chunk files and at most a stray temporary (removed on resume).
On a re-run with the same ``--out``, a chunk whose file reads back with the expected row count is
skipped; any other file is recomputed. ``sweep.json`` records what the directory holds (scenario
data, controller, draws, seed, chunk size): resuming a different sweep into it is refused. A full
disk surfaces as a one-line error naming the directory; the chunks already written stay valid.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from risefly.errors import InputError, RiseflyError

MANIFEST = "sweep.json"


def chunk_path(out: Path, c: int) -> Path:
    """Final path of chunk ``c``."""
    return out / f"chunk-{c:06d}.parquet"


def prepare(out: Path, manifest: dict[str, Any]) -> None:
    """Create ``out`` and its manifest, or check that an existing one describes the same sweep."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create --out {out}: {exc.strerror}") from None
    path = out / MANIFEST
    text = json.dumps(manifest, indent=1, sort_keys=True, default=str)
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            old = None
        if old is not None and old != json.loads(text):
            raise InputError(
                f"--out {out} holds another sweep (different scenario, controller, draws, seed or chunk size); "
                "use a new --out directory"
            )
        if old is not None:
            return
    for stray in out.glob(".chunk-*.tmp*"):
        stray.unlink(missing_ok=True)
    _atomic_write_bytes(path, (text + "\n").encode())


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RiseflyError(f"cannot write {path}: {exc.strerror} (chunks already written stay valid)") from None


def write_chunk(out: Path, c: int, cols: dict[str, np.ndarray]) -> Path:
    """Write chunk ``c`` atomically (temporary file, fsync, ``os.replace``); returns its path."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = chunk_path(out, c)
    tmp = out / f".chunk-{c:06d}.tmp{os.getpid()}"
    try:
        pq.write_table(pa.table(cols), tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RiseflyError(f"cannot write {path}: {exc.strerror} (chunks already written stay valid)") from None
    return path


def chunk_done(out: Path, c: int, rows: int) -> bool:
    """Whether chunk ``c``'s file exists and reads back with ``rows`` rows."""
    import pyarrow.parquet as pq

    path = chunk_path(out, c)
    if not path.exists():
        return False
    try:
        return pq.read_metadata(path).num_rows == rows
    except Exception:  # noqa: BLE001 (any unreadable file is recomputed)
        return False


def read_column(out: Path, c: int, name: str) -> np.ndarray:
    """One column of a chunk file."""
    import pyarrow.parquet as pq

    return pq.read_table(chunk_path(out, c), columns=[name]).column(name).to_numpy()


def read_results(out: Path, chunks: int | None = None) -> Any:
    """All chunk files of ``out`` as one pandas DataFrame sorted by run index."""
    import pandas as pd
    import pyarrow.parquet as pq

    out = Path(out)
    paths = sorted(out.glob("chunk-*.parquet"))
    if chunks is not None:
        paths = [chunk_path(out, c) for c in range(chunks)]
    if not paths:
        raise InputError(f"no results in {out}")
    frame = pd.concat([pq.read_table(p).to_pandas() for p in paths], ignore_index=True)
    return frame.sort_values("run", kind="stable").reset_index(drop=True)


class Progress:
    """A one-line progress bar on stderr: done/total, rate, ETA, running failures and their bound.

    Parameters
    ----------
    total : int
        Runs in the sweep.
    label : str
    stream : file, optional
        Default ``sys.stderr``; ``None`` disables the bar.
    """

    def __init__(self, total: int, label: str, stream: TextIO | None = sys.stderr) -> None:
        self.total = total
        self.label = label
        self.stream = stream
        self.done = 0
        self.failures = 0
        self._t0 = time.perf_counter()
        self._fresh = 0
        self._last = 0.0

    def add(self, runs: int, failures: int, fresh: bool = True) -> None:
        """Count ``runs`` more runs (``fresh``: computed now, not read back) with ``failures`` failed."""
        self.done += runs
        self.failures += failures
        if fresh:
            self._fresh += runs
        now = time.perf_counter()
        if now - self._last > 0.5 or self.done >= self.total:
            self._last = now
            self.show()

    def show(self) -> None:
        """Redraw the bar."""
        if self.stream is None:
            return
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        elapsed = time.perf_counter() - self._t0
        rate = self._fresh / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        bound = upper_bound(self.failures, self.done) if self.done else 1.0
        eta_txt = f"{eta:.0f} s" if math.isfinite(eta) else "?"
        self.stream.write(
            f"\r{self.label} [{bar}] {100 * frac:5.1f}% {self.done}/{self.total} runs, {rate:.0f} runs/s, "
            f"ETA {eta_txt}, failures {self.failures} (p <= {bound:.2g} at 95 %)"
        )
        if self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def upper_bound(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper bound on a failure probability after k failures in n runs."""
    from scipy.stats import beta

    if k >= n:
        return 1.0
    return float(beta.ppf(confidence, k + 1, n - k))
