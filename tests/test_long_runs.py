"""Long horizons: chunked loop, decimated or no record, metrics streamed in the loop."""

import re
from dataclasses import replace

import numpy as np
import pytest

import risefly.engine.compiled as engine_compiled
from risefly.engine import simulate
from risefly.errors import InputError
from risefly.metrics import compute_metrics
from risefly.scenario import load_scenario


def _flat(metrics):
    out = {}
    for key, val in metrics.as_dict().items():
        out.update({(key, k): v for k, v in val.items()} if isinstance(val, dict) else {(key,): val})
    return out


@pytest.mark.parametrize("name", ["robust", "robust_adaptive", "pid"])
def test_streamed_metrics_equal_the_record_metrics(name):
    sc = load_scenario("osprey", {"horizon": 6.0, "controller": {"name": name}})
    full = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    none = simulate(sc.plant, sc.controller, sc.reference, sc.x0, replace(sc.options, record=False))
    assert none.y.shape == (0, 4) and none.meta["samples"] == full.t.size
    a, b = _flat(compute_metrics(full, Q=2.0, R=0.5)), _flat(compute_metrics(none, Q=2.0, R=0.5))
    for key, val in a.items():
        assert b[key] == pytest.approx(val, rel=1e-12, abs=1e-300), key


@pytest.mark.parametrize("chunk", [7, 300, 5121])
def test_streamed_metrics_in_chunks_that_straddle_blocks_and_the_ring(monkeypatch, chunk):
    """The loop folds e, u, y_m in blocks of BLOCK samples, at the ring's end and at every return."""
    sc = load_scenario("osprey", {"horizon": 6.0})
    full = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    monkeypatch.setattr(engine_compiled, "CHUNK_SAMPLES", chunk)
    none = simulate(sc.plant, sc.controller, sc.reference, sc.x0, replace(sc.options, record=False))
    a, b = _flat(compute_metrics(full, Q=2.0, R=0.5)), _flat(compute_metrics(none, Q=2.0, R=0.5))
    for key, val in a.items():
        assert b[key] == pytest.approx(val, rel=1e-12, abs=1e-300), key


def test_streamed_metrics_of_a_diverged_run_cover_its_samples():
    sc = load_scenario("osprey", {"dt": 0.005})
    full = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    none = simulate(sc.plant, sc.controller, sc.reference, sc.x0, replace(sc.options, record=False))
    assert full.status == none.status == "diverged" and none.meta["samples"] == full.t.size
    a, b = _flat(compute_metrics(full)), _flat(compute_metrics(none))
    for key, val in a.items():
        assert b[key] == pytest.approx(val, rel=1e-12, abs=1e-300), key


def test_decimated_record_holds_every_kth_sample_and_all_sample_metrics():
    sc = load_scenario("twin_rotor", {"horizon": 3.0})
    full = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    dec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, replace(sc.options, record_every=7))
    assert np.array_equal(dec.y, full.y[::7]) and np.array_equal(dec.t, full.t[::7])
    assert dec.dt == pytest.approx(7 * full.dt)
    a, b = _flat(compute_metrics(full)), _flat(compute_metrics(dec))
    assert all(b[k] == pytest.approx(v, rel=1e-12) for k, v in a.items())


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_a_run_in_chunks_is_bit_identical(monkeypatch, integrator):
    sc = load_scenario("osprey", {"horizon": 0.5, "controller": {"name": "nn_robust"}})
    opt = replace(sc.options, integrator=integrator, substeps=2)
    whole = simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt)
    monkeypatch.setattr(engine_compiled, "CHUNK_SAMPLES", 7)
    chunked = simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt)
    for key in ("x", "x_m", "u", "u_cmd"):
        assert np.array_equal(getattr(whole, key), getattr(chunked, key)), key
    assert np.array_equal(whole.meta["controller_state"], chunked.meta["controller_state"])


def test_divergence_without_a_record_still_says_when_and_where():
    sc = load_scenario("osprey", {"dt": 0.005})
    rec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, replace(sc.options, record=False))
    full = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    assert rec.status == full.status == "diverged" and rec.failure == full.failure


def test_a_record_that_cannot_fit_is_refused_before_the_run():
    sc = load_scenario("osprey", {"horizon": 1e9})
    with pytest.raises(InputError, match="record-every"):
        simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    with pytest.raises(InputError, match="record_every must be a positive integer"):
        replace(sc.options, record_every=0)


def test_cli_streams_without_out_and_decimates_with_record_every(tmp_path, capsys):
    import json

    from risefly.cli import main

    assert main(["simulate", "twin_rotor", "--horizon", "2", "--json"]) == 0
    streamed = json.loads(capsys.readouterr().out)
    assert streamed["D"] == [1.0, 1.0]
    assert (
        main(["simulate", "twin_rotor", "--horizon", "2", "--json", "--out", str(tmp_path), "--record-every", "5"]) == 0
    )
    recorded = json.loads(capsys.readouterr().out)
    assert np.load(tmp_path / "timeseries.npz")["y"].shape == (401, 2)  # 2001 samples, every 5th
    for name, val in recorded["metrics"]["rms_error"].items():
        assert streamed["metrics"]["rms_error"][name] == pytest.approx(val, rel=1e-12)
    assert main(["simulate", "osprey", "--horizon", "1e9", "--out", str(tmp_path / "big")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "record-every" in err


def test_scenario_file_that_is_not_utf8_is_one_line(tmp_path, capsys):
    from risefly.cli import main

    bad = tmp_path / "latin1.toml"
    bad.write_bytes('horizon = 1.0\nname = "caf\xe9"\n'.encode("latin-1"))
    assert main(["simulate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not valid UTF-8" in err


def test_record_every_below_one_is_one_line(capsys):
    from risefly.cli import main

    assert main(["simulate", "twin_rotor", "--horizon", "1", "--record-every", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--record-every must be a positive integer" in err and "Traceback" not in err


# ------------------------------------------------------------ progress and interruption of a long run


@pytest.fixture()
def signals_enabled():
    """SIGINT and SIGTERM at their interactive dispositions, whatever this test process inherited."""
    import signal

    before = {s: signal.signal(s, h) for s, h in ((signal.SIGINT, signal.default_int_handler),
                                                  (signal.SIGTERM, signal.SIG_DFL))}  # fmt: skip
    yield
    for s, h in before.items():
        signal.signal(s, h)


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_signal_ends_an_interruptible_run_at_a_chunk_with_what_was_run(monkeypatch, signals_enabled, signame):
    import os
    import signal

    import risefly.engine.watch as watch

    sig = getattr(signal, signame)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    sc = load_scenario("osprey", {"horizon": 10.0})
    monkeypatch.setattr(engine_compiled, "CHUNK_SAMPLES", 1000)
    after = watch.Watch.after
    calls = []

    def third_chunk_signals(self, count):  # the signal arrives while the loop runs, as a user's would
        calls.append(count)
        if len(calls) == 3:
            os.kill(os.getpid(), sig)
        return after(self, count)

    monkeypatch.setattr(watch.Watch, "after", third_chunk_signals)
    for record in (True, False):
        calls.clear()
        opt = replace(sc.options, record=record)
        rec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt, interruptible=True)
        assert rec.status == "interrupted" and not rec.ok and rec.meta["signal"] == signame
        samples = calls[-1]  # the run ends with the chunk in which the signal came
        assert len(calls) == 3 and rec.meta["samples"] == samples and 2000 <= samples <= 3000  # chunks <= 1000
        t_end = (samples - 1) * sc.options.dt
        assert rec.failure.startswith(f"interrupted by {signame} at t = {t_end:.6g} s of 10 s")
        assert {s: signal.getsignal(s) for s in handlers} == handlers  # restored
        # what was run is what a run of that horizon gives: record, streamed metrics and controller state
        short = simulate(sc.plant, sc.controller, sc.reference, sc.x0, replace(opt, horizon=t_end))
        assert short.ok and rec.t.size == short.t.size == (samples if record else 0)
        assert np.array_equal(rec.y, short.y) and np.array_equal(rec.u, short.u)
        assert np.array_equal(rec.meta["controller_state"], short.meta["controller_state"])
        assert _flat(compute_metrics(rec)) == _flat(compute_metrics(short))


def test_a_watched_run_that_is_not_stopped_is_the_same_run(monkeypatch):
    import risefly.engine.watch as watch

    sc = load_scenario("osprey", {"horizon": 3.0})
    plain = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    # chunks of 300, then sized by wall time up to 1000, those in the first 1000 samples on its one u_m table
    monkeypatch.setattr(engine_compiled, "CHUNK_SAMPLES", 1000)
    monkeypatch.setattr(watch, "FIRST_CHUNK", 300)
    watched = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options, progress=False, interruptible=True)
    assert watched.ok and "signal" not in watched.meta
    for key in ("x", "x_m", "u", "u_cmd"):
        assert np.array_equal(getattr(plain, key), getattr(watched, key)), key


def test_watched_chunks_last_about_chunk_wall_s_whatever_the_cost_per_sample(monkeypatch):
    import risefly.engine.watch as watch

    clock = [100.0]
    monkeypatch.setattr(watch.time, "perf_counter", lambda: clock[0])
    with watch.Watch(10**9, 1e-3, 65536, False, False, "test") as w:
        assert w.first == watch.FIRST_CHUNK
        clock[0] += 0.5  # a slow loop: 122 us per sample
        assert w.after(4096) == int(watch.CHUNK_WALL_S / (0.5 / 4096))
        clock[0] += 1e-3  # a fast one: the largest chunk
        assert w.after(8192) == 65536
        clock[0] += 10.0  # slower than a sample per CHUNK_WALL_S: one sample at a time
        assert w.after(8193) == 1


def test_the_bar_shows_only_for_a_long_run_and_only_when_asked(monkeypatch, capsys):
    import io

    import risefly.engine.watch as watch

    sc = load_scenario("osprey", {"horizon": 200.0})
    opt = replace(sc.options, record=False)
    short = io.StringIO()
    simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt, progress=short)  # about 40 ms: no bar
    assert short.getvalue() == ""
    monkeypatch.setattr(watch, "PROGRESS_AFTER_S", 1e-3)  # every run predicted long
    simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt)  # a library call that asked for nothing
    simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt, interruptible=True)
    assert capsys.readouterr().err == ""
    bar = io.StringIO()
    simulate(sc.plant, sc.controller, sc.reference, sc.x0, opt, progress=bar)
    lines = bar.getvalue().replace("\r", "\n").split("\n")
    assert re.search(r"robust on osprey: .*\| [\d.k]+/200 s simulated \[00:00<00:00, ", lines[1]), lines
    assert "100%" in bar.getvalue() and bar.getvalue().endswith("\n")


def _read_until(fds, proc, pattern, timeout):
    """Read the child's fds until ``pattern`` is in the last one's text, or until they close.

    Returns the bytes read per fd and when the child was first seen ended (None while it runs).
    """
    import os
    import select
    import time

    bufs = {fd: b"" for fd in fds}
    open_fds = set(fds)
    ended = None
    deadline = time.monotonic() + timeout
    while open_fds and time.monotonic() < deadline:
        if pattern is not None and re.search(pattern, bufs[fds[-1]].decode(errors="replace")):
            break
        ready, _, _ = select.select(list(open_fds), [], [], 0.02)
        for fd in ready:
            try:
                chunk = os.read(fd, 65536)
            except OSError:  # a pty whose child side closed
                chunk = b""
            if chunk:
                bufs[fd] += chunk
            else:
                open_fds.discard(fd)
        if ended is None and proc.poll() is not None:
            ended = time.monotonic()
    return bufs, ended


@pytest.mark.parametrize(("signame", "code", "tty"), [("SIGINT", 130, True), ("SIGTERM", 143, False)])
def test_a_signal_stops_a_long_cli_run_within_a_second_with_partial_metrics(signame, code, tty):
    """``simulate osprey --horizon 1e9`` (40 hours): a bar with an ETA, then SIGINT or SIGTERM, as a user's."""
    import fcntl
    import json
    import math
    import os
    import signal
    import struct
    import subprocess
    import sys
    import termios
    import time

    from signal_util import sigint_as_in_a_terminal

    if tty:  # stderr a terminal, as for a user at one
        master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    else:  # stderr a pipe, as for a job's log
        master, slave = os.pipe()
    proc = subprocess.Popen([sys.executable, "-m", "risefly.cli", "simulate", "osprey", "--horizon", "1e9", "--json"],
                            stdout=subprocess.PIPE, stderr=slave, preexec_fn=sigint_as_in_a_terminal)  # fmt: skip
    os.close(slave)
    out_fd = proc.stdout.fileno()
    try:
        eta = r"robust on osprey: +0%\|.*\| [\d.k]+/1\.00G s simulated \[00:0\d<\d+:\d\d:\d\d, [\d.k]+s/s\]"
        bufs, _ = _read_until([out_fd, master], proc, eta, timeout=240)  # the first run compiles (a minute at most)
        err = bufs[master].decode(errors="replace")
        assert proc.poll() is None, err
        assert re.search(eta, err), err  # the bar, with an ETA of hours, on its first line
        sent = time.monotonic()
        proc.send_signal(getattr(signal, signame))
        more, ended = _read_until([out_fd, master], proc, None, timeout=30)
        proc.wait(timeout=30)
        took = (ended or time.monotonic()) - sent
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    out = (bufs[out_fd] + more[out_fd]).decode()
    err += more[master].decode(errors="replace")
    assert proc.returncode == code, err
    assert took < 1.0, f"{took:.2f} s from {signame} to exit"
    payload = json.loads(out)  # stdout is the one JSON object, the bar went to stderr
    assert payload["partial"] is True and payload["status"] == "interrupted"
    assert payload["interrupted"]["signal"] == signame and 0 < payload["interrupted"]["t"] < 1e9
    assert payload["horizon"] == 1e9 and payload["failure"].startswith(f"interrupted by {signame} at t = ")
    values = [v for d in payload["metrics"].values() for v in (d.values() if isinstance(d, dict) else [d])]
    assert len(values) > 20 and all(math.isfinite(v) for v in values)
    assert f"risefly: interrupted by {signame} at t = " in err and "Traceback" not in err
