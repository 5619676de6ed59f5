"""Cost of one rig tick (read bytes -> command frame), compiled against a Python baseline, in one run.

The compiled tick is ``risefly rig run``'s (:func:`risefly.rig.tick.rig_tick`: decode, checks,
arming, controller sample, limits, encode, log row in one call). The baseline does the same work as
the loop did before that call existed: a Python decoder (``struct`` and a table CRC), a Python check
loop, a call of the compiled :func:`risefly.fdm.sample.flight_sample` (its specialisation, bound
once: :func:`risefly.jit.specialisation`), and a Python encoder. Both decode the same frames and
must send the same command bytes (checked first).

Two regimes, interleaved in blocks: **hot** (ticks back to back) and **sleeping** (a 1 ms sleep
between ticks, as a 1 kHz loop does: the caches go cold in between, which is what the real loop
sees). No pty and no clock waits: this isolates the tick's own cost from the machine's scheduling
(``bench_rig.py`` measures the whole loop over a pty).

    python benchmarks/bench_tick.py [--ticks 4000] [--blocks 6]
"""

from __future__ import annotations

import argparse
import math
import struct
import time

import numpy as np

from risefly.fdm.sample import Law, RefModel, SampleBuffers, SampleInputs, flight_sample
from risefly.jit import specialisation
from risefly.rig import protocol as proto
from risefly.rig import tick as tk
from risefly.rig.config import load_rig
from risefly.rig.loop import RigLoop

_CRC = [0] * 256
for _b in range(256):
    _c = _b
    for _ in range(8):
        _c = (_c >> 1) ^ 0x8408 if _c & 1 else _c >> 1
    _CRC[_b] = _c


def _crc(data: bytes) -> int:
    crc = 0xFFFF
    for b in data:
        crc = (crc >> 8) ^ _CRC[(crc ^ b) & 0xFF]
    return crc


class PythonTick:
    """The pre-compiled-tick path: Python decode, checks, controller call, rate limit, encode."""

    def __init__(self, loop: RigLoop) -> None:
        self.lp = loop
        m = loop.scen.plant.m
        self.y, self.u_cmd, self.u_sat, self.ym, self.e = (np.zeros(m) for _ in range(5))
        self.xm, self.nxt = loop.reference.x_m0.copy(), np.zeros(loop.reference.n)
        self.ref = np.zeros(3 * loop.reference.n if loop.reads_ref else 0)
        self.saved = np.zeros(2 * m)
        self.state = loop.ctrl.initial_state()
        self.u_prev = np.zeros(m)
        self.k, self.seq, self.buf = 0, 1, bytearray()
        self.um_rows = list(loop.um)
        self.m_low, self.m_high = loop.m_low, loop.m_high
        self.law = Law(params=loop.params, state=self.state, limits=loop.limits, anti_windup=loop.anti_windup)
        self.model = RefModel(A=loop.Am, B=loop.Bm, C=loop.C, Ad=loop.Ad, Bd=loop.Bd)
        self.out = SampleBuffers(xm=self.xm, ref=self.ref, u=self.u_cmd, u_app=self.u_sat, ym=self.ym, e=self.e,
                                 nxt=self.nxt, saved=self.saved)  # fmt: skip
        self.sample = specialisation(flight_sample, loop.tag, self.law, self.model, self._inputs(0), self.out)

    def _inputs(self, k: int) -> SampleInputs:
        lp, rows = self.lp, self.um_rows
        return SampleInputs(t=k * lp.dt, dt=lp.dt, y=self.y, um=rows[k], um_prev=rows[k - 1] if k else rows[0],
                            xv=self.ref)  # fmt: skip

    def tick(self, data: bytes) -> bytes:
        lp, buf = self.lp, self.buf
        buf += data
        frame = None
        while True:  # the former Python decoder, reduced to the happy path plus resync
            i = buf.find(proto.MAGIC)
            if i < 0 or len(buf) - i < 5:
                break
            n = buf[i + 4]
            size = proto.frame_size(n)
            if len(buf) - i < size:
                break
            if _crc(memoryview(buf)[i + 2 : i + size - 2]) != buf[i + size - 2] | (buf[i + size - 1] << 8):
                del buf[: i + 1]
                continue
            frame = struct.unpack_from(f"<{n}f", buf, i + proto.HEADER_SIZE)
            del buf[: i + size]
        if frame is not None:
            for i in range(len(self.y)):
                v = frame[lp.meas_pos[i]]
                self.y[i] = v
                if not (self.m_low[i] <= v <= self.m_high[i] and math.isfinite(v)):
                    raise RuntimeError("out of range")
        self.sample(lp.tag, self.law, self.model, self._inputs(self.k), self.out)
        self.k += 1
        out = [0.0] * len(self.y)
        for i in range(len(self.y)):
            r = lp.rate_dt[i]
            lo, hi = self.u_prev[i] - r, self.u_prev[i] + r
            c = self.u_sat[i]
            self.u_prev[i] = lo if c < lo else hi if c > hi else c
            out[lp.cmd_pos[i]] = self.u_prev[i]
        body = struct.pack("<2sBBBBII", proto.MAGIC, 1, proto.COMMAND, len(out), proto.FLAG_ARMED, self.seq, 0)
        body += struct.pack(f"<{len(out)}f", *out)
        self.seq += 1
        return body + struct.pack("<H", _crc(body[2:]))


def armed_loop() -> RigLoop:
    scen, rig = load_rig("twin_rotor_rig")
    loop = RigLoop(scen, rig, link=None, status=False)  # type: ignore[arg-type]
    loop._prepare(3600.0)
    for s in range(rig.arm_after):
        loop.ist[tk.I.tick] = s
        loop._tick(tk.READ | tk.WRITE, proto.encode(proto.MEASUREMENT, s + 1, 0, [0.0, 0.0]))
    assert loop.ist[tk.I.state] == tk.ARMED
    loop.ist[tk.I.t_us] = 0
    return loop


def compiled_tick(loop: RigLoop):
    def tick(data: bytes) -> bytes:
        loop._tick(tk.READ | tk.WRITE, data)
        loop.ist[tk.I.tick] += 1
        return loop.wire.tobytes()

    return tick


def frames(count: int, first_seq: int) -> list[bytes]:
    rng = np.random.default_rng(7)
    y = np.float32(rng.normal(0.0, 2.0, (count, 2)))
    return [proto.encode(proto.MEASUREMENT, first_seq + k, k * 1000, list(map(float, y[k]))) for k in range(count)]


def timed(tick, data: list[bytes], sleep_s: float) -> np.ndarray:
    out = np.empty(len(data))
    clock = time.perf_counter_ns
    for k, d in enumerate(data):
        if sleep_s:
            time.sleep(sleep_s)
        t = clock()
        tick(d)
        out[k] = clock() - t
    return out * 1e-3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=4000)
    ap.add_argument("--blocks", type=int, default=6)
    args = ap.parse_args()
    # both must send the same command frames on the same measurement frames (armed alike, t_us 0)
    lc, lp = armed_loop(), armed_loop()
    comp, py = compiled_tick(lc), PythonTick(lp)
    py.k, py.seq, py.state[:] = lp.k_ctrl, int(lp.ist[tk.I.cmd_seq]), lp.state
    py.xm[:], py.u_prev[:] = lp.arrays.views.xm, lp.arrays.views.u_prev
    check = frames(2000, 1000)
    differ = sum(comp(d) != py.tick(d) for d in check)
    print(f"check: {len(check)} ticks, {differ} command frames differ between the compiled and the Python tick")
    if differ:
        raise SystemExit("the two ticks disagree: timings not comparable")
    data = frames(args.ticks * args.blocks * 2, 10_000)
    lc4, lp4 = armed_loop(), armed_loop()
    impls = {"compiled": compiled_tick(lc4), "python": PythonTick(lp4).tick}
    res: dict[tuple[str, str], list[np.ndarray]] = {}
    k = 0
    for _ in range(args.blocks):
        for regime, sleep_s in (("hot", 0.0), ("sleeping 1 ms", 1e-3)):
            for name, fn in impls.items():
                chunk = data[k : k + args.ticks // 2]
                k += args.ticks // 2
                res.setdefault((name, regime), []).append(timed(fn, chunk, sleep_s))
    print(f"one tick (decode -> command frame) [us], {args.blocks} interleaved blocks of {args.ticks // 2} ticks each:")
    for regime in ("hot", "sleeping 1 ms"):
        q = {}
        for name in impls:
            t = np.concatenate(res[(name, regime)])
            q[name] = {p: float(np.percentile(t, p)) for p in (50, 99, 99.9)}
            qs = "  ".join(f"p{p:g} {v:7.2f}" for p, v in q[name].items())
            print(f"  {regime:14s} {name:9s} {qs}")
        print(f"  {regime:14s} python / compiled: p50 {q['python'][50] / q['compiled'][50]:.1f}x, "
              f"p99 {q['python'][99] / q['compiled'][99]:.1f}x")  # fmt: skip


if __name__ == "__main__":
    main()
