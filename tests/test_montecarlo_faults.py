"""Sweeps that survive: a Dask cluster equals the local backend; killed workers and drivers lose nothing."""

import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pandas as pd
import pytest

from risefly.montecarlo import store
from risefly.montecarlo.runner import run_sweep
from risefly.montecarlo.stats import summarize
from risefly.montecarlo.sweep import SweepSpec
from risefly.scenario import read_scenario
from risefly.tuning import write_scenario

pytestmark = pytest.mark.slow


@pytest.fixture()
def short_scenario(tmp_path):
    data, _ = read_scenario("osprey_montecarlo")
    data["horizon"] = 2.0
    path = tmp_path / "mc.toml"
    write_scenario(data, path)
    return str(path)


def frames_equal(a, b):
    pd.testing.assert_frame_equal(a, b, check_exact=True)


@pytest.fixture()
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
    ) as c:
        yield c


def test_dask_equals_local_and_survives_a_killed_worker(tmp_path, short_scenario, cluster):
    from distributed import Client

    spec = SweepSpec(short_scenario, draws=6500, chunk_size=1000)
    local = run_sweep(spec, tmp_path / "local", progress=False)
    assert local.chunks_computed == 7
    want = store.read_results(tmp_path / "local")

    # plain Dask run: the same Parquet content
    run_sweep(spec, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    frames_equal(store.read_results(tmp_path / "dask"), want)

    # a worker SIGKILLed while chunks are in flight: Dask reschedules, every run is written exactly once
    with Client(cluster.scheduler_address) as client:
        pids = list(client.run(os.getpid).values())
    killed = []

    def kill_one(c):
        if not killed:
            os.kill(pids[0], signal.SIGKILL)
            killed.append(c)

    out = run_sweep(spec, tmp_path / "killed", scheduler=cluster.scheduler_address, progress=False, on_chunk=kill_one)
    assert killed and out.chunks_computed == 7
    got = store.read_results(tmp_path / "killed")
    assert got["run"].tolist() == list(range(6500))
    frames_equal(got, want)


def test_driver_sigkill_then_resume(tmp_path, short_scenario):
    out = tmp_path / "mc"
    cmd = [
        sys.executable,
        "-m",
        "risefly.cli",
        "montecarlo",
        short_scenario,
        "--draws",
        "12000",
        "--chunk-size",
        "1000",
        "--workers",
        "1",
        "--out",
        str(out),
        "--no-progress",
        "--worst",
        "0",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 300
    try:
        while len(list((out / "robust").glob("chunk-*.parquet"))) < 2:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.time() < deadline
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    written = len(list((out / "robust").glob("chunk-*.parquet")))
    assert 2 <= written < 12
    # whatever was on disk is whole: each chunk file reads back with its 1000 rows
    for p in (out / "robust").glob("chunk-*.parquet"):
        assert len(pd.read_parquet(p)) == 1000
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    resumed = store.read_results(out / "robust")
    assert resumed["run"].tolist() == list(range(12000))
    ref = tmp_path / "ref"
    run_sweep(SweepSpec(short_scenario, draws=12000, chunk_size=1000), ref / "robust", progress=False)
    whole = store.read_results(ref / "robust")
    frames_equal(resumed, whole)
    names = [c for c in whole.columns if c.startswith(("A[", "B[", "x0[", "gust."))]
    assert summarize(resumed, names) == summarize(whole, names)


def test_threaded_local_equals_one_thread(tmp_path, short_scenario):
    spec = SweepSpec(short_scenario, draws=2000, chunk_size=1000)
    run_sweep(spec, tmp_path / "a", workers=1, progress=False)
    run_sweep(spec, tmp_path / "b", workers=2, progress=False)
    frames_equal(store.read_results(tmp_path / "a"), store.read_results(tmp_path / "b"))
    assert np.all(store.read_results(tmp_path / "a")["chunk"].to_numpy() == np.repeat([0, 1], 1000))
    assert threading.active_count() >= 1


def _small_disk():
    import resource

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
    resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))  # below one chunk file (about 100 kB)


def test_full_disk_is_one_line_and_resumable(tmp_path, short_scenario):
    out = tmp_path / "mc"
    cmd = [
        sys.executable,
        "-m",
        "risefly.cli",
        "montecarlo",
        short_scenario,
        "--draws",
        "2000",
        "--chunk-size",
        "1000",
        "--out",
        str(out),
        "--no-progress",
        "--worst",
        "0",
        "--horizon",
        "0.5",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, preexec_fn=_small_disk)
    assert res.returncode == 1, res.stderr
    # which chunk meets the full disk first depends on the order the workers finish in
    assert res.stderr.count("\n") == 1 and "cannot write" in res.stderr and re.search(r"chunk-\d{6}", res.stderr)
    assert not list((out / "robust").glob("chunk-*.parquet")) and not list((out / "robust").glob(".chunk-*"))
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert store.read_results(out / "robust")["run"].tolist() == list(range(2000))
