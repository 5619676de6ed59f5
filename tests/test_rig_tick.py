"""The rig loop's compiled tick in-process, byte stream in, command frame out (no clock, no pty).

The real-time behaviour over a pseudo-terminal is tested in test_rig_faults / test_rig_e2e; this
file pins the state machine of one tick: arming, each fault the tick latches, the first-fault-wins
latch, catch-up steps, the end of the run, and the commands against the controller's own sample.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rig_util import rig_scenario
from risefly.fdm.sample import Law, RefModel, SampleBuffers, SampleInputs, flight_sample
from risefly.rig import protocol as proto
from risefly.rig import tick as tk
from risefly.rig.config import parse_rig
from risefly.rig.log import F_CATCHUP, F_NEW, F_STEPPED
from risefly.rig.loop import RigLoop
from risefly.scenario import load_scenario

ARM_AFTER = 5


def _loop(tmp_path, duration=1.0, **rig):
    sc = load_scenario(str(rig_scenario(tmp_path, arm_after=ARM_AFTER, **rig)))
    loop = RigLoop(sc, parse_rig(sc.data["rig"], sc.plant), link=None, status=False)  # type: ignore[arg-type]
    loop._prepare(duration)
    return loop


class Device:
    """Measurement frames as the device sends them, and the tick driven as the loop drives it."""

    def __init__(self, loop):
        self.loop, self.seq, self.tick = loop, 0, 0
        self.commands = proto.Decoder(kind=proto.COMMAND, n_values=2)

    def frame(self, y, flags=0):
        self.seq += 1
        return proto.encode(proto.MEASUREMENT, self.seq, self.seq * 2000, y, flags)

    def step(self, data=b"", pre_host=0):
        ist = self.loop.ist
        ist[tk.I.tick], ist[tk.I.pre_host], ist[tk.I.pre_link] = self.tick, pre_host, 0
        self.loop._tick(tk.READ | tk.WRITE, data)
        self.tick += 1
        (cmd,) = self.commands.feed(self.loop.wire.tobytes())
        return cmd


def test_disarmed_commands_safe_then_arms_after_n_fresh_frames(tmp_path):
    loop = _loop(tmp_path)
    dev = Device(loop)
    for k in range(ARM_AFTER - 1):
        cmd = dev.step(dev.frame([0.1, 0.2]))
        assert loop.ist[tk.I.state] == tk.DISARMED and cmd.flags == 0 and cmd.values == (0.0, 0.0)
        assert cmd.seq == k + 1  # 0 is the hello frame's
    dev.step()  # a tick without a frame does not count towards arming
    assert loop.ist[tk.I.state] == tk.DISARMED
    cmd = dev.step(dev.frame([0.1, 0.2]))
    assert loop.ist[tk.I.state] == tk.ARMED and loop.ist[tk.I.armed_now] == 1
    assert cmd.flags & proto.FLAG_ARMED and loop.k_ctrl == 1


def test_out_of_range_while_disarmed_restarts_the_count_without_a_fault(tmp_path):
    loop = _loop(tmp_path)
    dev = Device(loop)
    for _ in range(ARM_AFTER - 1):
        dev.step(dev.frame([0.0, 0.0]))
    dev.step(dev.frame([500.0, 0.0]))  # pitch rate range is +-97.4 deg/s
    assert loop.ist[tk.I.state] == tk.DISARMED and loop.ist[tk.I.good] == 0 and loop.ist[tk.I.fault] == 0


def _armed(tmp_path, **rig):
    loop = _loop(tmp_path, **rig)
    dev = Device(loop)
    for _ in range(ARM_AFTER):
        dev.step(dev.frame([0.0, 0.0]))
    assert loop.ist[tk.I.state] == tk.ARMED
    return loop, dev


def _corrupted(dev, count):
    """``count`` frames, each with one flipped bit in its CRC'd bytes (CRC-16 catches every one)."""
    frames = [bytearray(dev.frame([0.0, 0.0])) for _ in range(count)]
    for f in frames:
        f[15] ^= 0x04
    return b"".join(bytes(f) for f in frames)


@pytest.mark.parametrize(
    ("case", "code", "bad_i"),
    [
        ("nan", tk.FAULT_RANGE, 1),
        ("below range", tk.FAULT_RANGE, 0),
        ("device watchdog", tk.FAULT_WATCHDOG, None),
        ("3 bad frames", tk.FAULT_BAD_RUN, None),
    ],
)
def test_each_frame_fault_sends_safe_in_the_same_tick(tmp_path, case, code, bad_i):
    loop, dev = _armed(tmp_path)
    raw = {
        "nan": lambda: dev.frame([0.0, math.nan]),
        "below range": lambda: dev.frame([-100.0, 0.0]),
        "device watchdog": lambda: dev.frame([0.0, 0.0], proto.FLAG_WATCHDOG),
        "3 bad frames": lambda: _corrupted(dev, 3),
    }[case]()
    cmd = dev.step(raw)
    assert loop.ist[tk.I.fault] == code and loop.ist[tk.I.state] == tk.FAULT
    assert cmd.flags == 0 and cmd.values == (0.0, 0.0)
    if bad_i is not None:
        assert loop.ist[tk.I.bad_i] == bad_i
    # latched: the next good frame changes nothing, and no second fault is reported
    cmd = dev.step(dev.frame([0.0, 0.0]))
    assert loop.ist[tk.I.state] == tk.FAULT and loop.ist[tk.I.fault] == 0 and cmd.flags == 0


def test_two_bad_frames_then_a_good_one_do_not_fault(tmp_path):
    loop, dev = _armed(tmp_path)
    dev.step(_corrupted(dev, 2) + dev.frame([0.0, 0.0]))
    assert loop.ist[tk.I.state] == tk.ARMED and loop.ist[tk.I.bad_run] == 0


def test_silent_link_faults_after_k_ticks_and_first_fault_wins(tmp_path):
    loop, dev = _armed(tmp_path, silent_ticks=4)
    for _ in range(3):
        assert dev.step().flags & proto.FLAG_ARMED  # held measurement: still armed
    dev.step(pre_host=tk.FAULT_SIGNAL)  # the 4th silent tick: the frame's own check comes first
    assert loop.ist[tk.I.fault] == tk.FAULT_SILENT and loop.ist[tk.I.silent] == 4


def test_host_fault_latches_when_the_frame_is_good(tmp_path):
    loop, dev = _armed(tmp_path)
    cmd = dev.step(dev.frame([0.0, 0.0]), pre_host=tk.FAULT_OVERRUN)
    assert loop.ist[tk.I.fault] == tk.FAULT_OVERRUN and cmd.flags == 0
    assert loop.ist[tk.I.flags] & F_STEPPED == 0  # not stepped once faulted


def test_run_ends_done_after_its_duration(tmp_path):
    loop, dev = _armed(tmp_path, duration=0.02)  # 10 ticks at 500 Hz
    for _ in range(9):
        dev.step(dev.frame([0.0, 0.0]))
        assert loop.ist[tk.I.fault] == 0
    cmd = dev.step(dev.frame([0.0, 0.0]))
    assert loop.ist[tk.I.fault] == tk.FAULT_DONE and cmd.flags == 0


def test_commands_are_the_controller_sample_clipped_and_rate_limited(tmp_path):
    """Every armed command equals flight_sample's (a separate compiled entry point) rate-limited."""
    loop, dev = _armed(tmp_path)
    ref = RigLoop(loop.scen, loop.rig, link=None, status=False)  # type: ignore[arg-type]
    ref._prepare(1.0)
    m, n = 2, loop.reference.n
    state, xm = ref.state, loop.reference.x_m0.copy()
    u, u_sat, ym, e, nxt, saved = (np.zeros(k) for k in (m, m, m, m, n, 2 * m))
    refbuf = np.zeros(3 * n if loop.reads_ref else 0)
    rng = np.random.default_rng(3)
    law = Law(params=ref.params, state=state, limits=ref.limits, anti_windup=ref.anti_windup)
    model = RefModel(A=ref.Am, B=ref.Bm, C=ref.C, Ad=ref.Ad, Bd=ref.Bd)
    out = SampleBuffers(xm=xm, ref=refbuf, u=u, u_app=u_sat, ym=ym, e=e, nxt=nxt, saved=saved)
    # the first armed sample was taken at arming with y = 0
    first = SampleInputs(t=0.0, dt=ref.dt, y=np.zeros(m), um=ref.um[0], um_prev=ref.um[0], xv=refbuf)
    flight_sample(ref.tag, law, model, first, out)
    u_prev = np.clip(u_sat, -ref.rate_dt, ref.rate_dt)
    for k in range(1, 200):
        y = np.float32(rng.normal(0.0, 5.0, m)).astype(float)
        cmd = dev.step(dev.frame(list(y)))
        inputs = SampleInputs(t=k * ref.dt, dt=ref.dt, y=y, um=ref.um[k], um_prev=ref.um[k - 1], xv=refbuf)
        flight_sample(ref.tag, law, model, inputs, out)
        u_prev = np.clip(u_sat, u_prev - ref.rate_dt, u_prev + ref.rate_dt)
        np.testing.assert_allclose(loop.u_cmd, u, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(loop.u_out, u_prev, rtol=1e-12, atol=1e-12)
        # the wire carries float32 of the applied command (scale 1, offset 0)
        np.testing.assert_array_equal(cmd.values, np.float32(u_prev))
    assert np.abs(u_prev).max() > 0.1  # the commands were not trivially zero


def test_catch_up_steps_hold_the_measurement_and_log_their_rows(tmp_path):
    loop, dev = _armed(tmp_path)
    k0 = loop.k_ctrl
    loop.ist[tk.I.tick] = dev.tick + 2
    loop._tick(tk.READ, dev.frame([1.0, 2.0]))
    assert loop.ist[tk.I.flags] == F_NEW and loop.k_ctrl == k0
    rows = []
    for _ in range(2):
        loop._tick(tk.CATCHUP)
        rows.append(loop.row.copy())
    loop._tick(tk.WRITE)
    assert loop.k_ctrl == k0 + 3 and loop.ist[tk.I.flags] == F_NEW | F_STEPPED
    col = loop.col
    for j, r in enumerate(rows):
        assert r[col.flags] == F_STEPPED | F_CATCHUP and list(r[col.y : col.y + 2]) == [1.0, 2.0]
        assert r[col.t_ctrl] == (k0 + j) * loop.dt  # controller time of each step
    assert loop.row[col.flags] == F_NEW | F_STEPPED and loop.row[col.t_ctrl] == (k0 + 2) * loop.dt


def test_the_tick_layouts_are_the_one_declaration_of_its_arrays_and_the_log_row(tmp_path):
    """I, CV and WV come from IST, CFG and WORK; the log header's columns and every row come from ROW."""
    loop = _loop(tmp_path)
    m, mu = loop.m, loop.ctrl.m
    ist = tk.IST.slices({"m": m, "mu": mu})
    assert all(getattr(tk.I, name) == s.start for name, s in ist.items())
    assert loop.ist.shape[0] == tk.IST.size({"m": m, "mu": mu})
    assert list(tk.CV) == list(range(len(tk.CFG.fields))) and list(tk.WV) == list(range(len(tk.WORK.fields)))
    cols = loop.header["columns"]
    assert len(cols) == loop.width == tk.ROW.size({"m": m, "mu": mu})
    for f in tk.ROW.fields:
        at = getattr(loop.col, f.name)
        assert cols[at] == f.name if f.size == "1" else cols[at].startswith(f.name + ".")
    # the work vectors lie where the offsets table in ist says, and the views are them
    for k, f in enumerate(tk.WORK.fields):
        view = getattr(loop.arrays.views, f.name)
        lo, hi = loop.ist[tk.I.work + k], loop.ist[tk.I.work + k + 1]
        assert view.shape[0] == hi - lo and (lo == hi or np.shares_memory(view, loop.arrays.work[lo:hi]))


def _run_script(dev, rehearse):
    """Arming, tracking, a corrupted frame, a silent tick, an out-of-range fault and the latched stop,
    each tick rehearsed first when ``rehearse`` (with the last tick's bytes, as the loop does);
    every tick's command frame, log row and the tick's and controller's arrays after it."""
    loop = dev.loop
    script = [dev.frame([0.01 * k, -0.02 * k]) for k in range(ARM_AFTER + 20)]
    script += [_corrupted(dev, 1), b"", dev.frame([0.3, 0.1]), dev.frame([-200.0, 0.0]), dev.frame([0.0, 0.0])]
    seen, last = [], b""
    for data in script:
        if rehearse:
            loop.rehearse(last)
        dev.step(data)
        last = data
        seen.append((loop.wire.copy(), loop.row.copy(), loop.ist.copy(), loop.arrays.work.copy(), loop.state.copy()))
    return seen


def test_a_rehearsed_tick_changes_nothing_of_the_run(tmp_path):
    plain = _run_script(Device(_loop(tmp_path)), rehearse=False)
    loop = _loop(tmp_path)
    rehearsed = _run_script(Device(loop), rehearse=True)
    assert len(plain) == len(rehearsed)
    for k, (a, b) in enumerate(zip(plain, rehearsed, strict=True)):
        for name, x, y in zip(("wire", "row", "ist", "work", "controller state"), a, b, strict=True):
            assert np.array_equal(x, y, equal_nan=True), f"tick {k}: {name} differs with the rehearsal"
    assert plain[-1][2][tk.I.state] == tk.FAULT  # the script did reach the fault it latches


def test_the_rehearsal_runs_the_next_tick_on_its_copies(tmp_path):
    loop, dev = _armed(tmp_path)
    data = dev.frame([0.2, -0.1])
    loop.rehearse(data)  # the bytes the next tick will read
    (_, shadow_regs, shadow_law, _, _), real = loop._rehearsal[2], loop.arrays
    assert shadow_regs.ist is not real.ist and shadow_law.state is not loop.state
    dev.step(data)
    assert np.array_equal(shadow_regs.wire, real.wire) and shadow_regs.wire.any()
    row = real.ist[tk.I.work + tk.WV.row]  # the log row holds the tick's index, set after the rehearsal
    assert np.array_equal(shadow_regs.work[:row], real.work[:row], equal_nan=True)
    assert np.array_equal(shadow_law.state, loop.state) and loop.state.any()


def test_no_rehearsal_when_turned_off_or_without_a_spin_window(tmp_path):
    assert _loop(tmp_path, rehearse=False)._rehearsal is None
    sc = load_scenario(str(rig_scenario(tmp_path, arm_after=ARM_AFTER)))
    lockstep = RigLoop(sc, parse_rig(sc.data["rig"], sc.plant), link=None, lockstep=True, status=False)  # type: ignore[arg-type]
    lockstep._prepare(1.0)
    assert lockstep._rehearsal is None
