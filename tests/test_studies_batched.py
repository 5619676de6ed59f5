"""The studies on the batched engine: the robustness study and the Table 7.2 set-up equal the single-run engine."""

import numpy as np
import pytest

from risefly.engine import simulate
from risefly.metrics import compute_metrics
from risefly.scenario import load_scenario
from risefly.studies import load_catalog, perturbed_plants
from risefly.studies.robustness import relative_rms_score, robustness_runs, robustness_sweep
from risefly.studies.table_7_2 import TABLE_7_2_METRICS, table_7_2_batched, table_7_2_runs
from signal_util import sigint_as_in_a_terminal


@pytest.mark.parametrize("study_id", ["beyond-robustness-osprey", "beyond-robustness-twin-rotor"])
def test_robustness_scores_equal_single_run_on_the_same_plants(study_id):
    study = next(s for s in load_catalog().studies if s.id == study_id)
    draws = 6
    ticks = []
    names = list(study.controllers)  # every law runs across lanes, by the lanes generated from its kernel
    res = robustness_runs(
        study.scenario, names, study.spread, draws, study.seed, ticks.append, study.overrides, study.threshold
    )
    assert sum(ticks) == draws * len(names)
    nominal = load_scenario(study.scenario, study.overrides)
    plants = perturbed_plants(nominal.plant, study.spread, draws, study.seed)
    # the single-run plants are the very plants the batched sweep flew, bit for bit
    sweep = robustness_sweep(study.scenario, "robust", study.spread, draws, study.seed, study.overrides)
    pert = sweep.perturbed(sweep.model.values(sweep.chunk_normals(0)))
    assert all(np.array_equal(p.A, pert["A"][r]) and np.array_equal(p.B, pert["B"][r]) for r, p in enumerate(plants))
    for name in names:
        sc = load_scenario(study.scenario, {**study.overrides, "controller": {"name": name}})
        single = []
        for p in plants:
            rec = simulate(p, sc.controller, sc.reference, sc.x0, sc.options)
            single.append(relative_rms_score(rec.y, rec.y_m) if rec.ok else np.inf)
        single = np.array(single)
        got = res[name].scores
        assert np.array_equal(np.isfinite(got), np.isfinite(single)), name
        ok = np.isfinite(single)
        assert np.all(np.abs(got[ok] - single[ok]) <= 1e-12 * single[ok]), (name, got - single)
        k = int(np.sum(~np.isfinite(single) | (single > study.threshold)))
        assert res[name].failures == k
        low, high = res[name].failure["clopper_pearson"]
        assert low <= k / draws <= high and high > 0.0


def _table_7_2_cells(cols, rec):
    """(label, batched, single-run) of every Table 7.2 metric of one run."""
    mt = compute_metrics(rec).as_dict()
    for _, (_, attr, _) in TABLE_7_2_METRICS.items():
        for signal, val in mt[attr].items():
            yield f"{attr}.{signal}", cols[f"{attr}.{signal}"], val


def test_table_7_2_set_up_in_the_batched_engine_equals_single_run():
    study = next(s for s in load_catalog().studies if s.id == "7.2")
    for name in study.controllers:
        batched = table_7_2_batched(name)
        recs = table_7_2_runs(name)
        assert len(batched) == len(recs) == 5
        for i, (cols, rec) in enumerate(zip(batched, recs, strict=True)):
            assert rec.ok and cols["samples"] == rec.t.size
            if name == "mackunis2009" and i == 0:
                continue  # ill-conditioned at the rounding level: see the test below
            for label, got, val in _table_7_2_cells(cols, rec):
                assert abs(got - val) <= 1e-11 * abs(val), (name, i, label, got, val)


def test_table_7_2_mackunis_from_rest_is_sensitive_to_rounding_in_both_engines():
    """MacKunis' run 1 (x(0) = 0) is not a well-conditioned function of the arithmetic.

    On the nominal Osprey from rest, the Sgn terms of (3.35) act on errors at the rounding level:
    the single-run engine itself moves its roll RMS error by several % when x(0) = 0 becomes
    1e-300 (an input change below any float64 rounding of the state). The batched engine, whose
    arithmetic differs at 1 ulp (sin polynomial, sparse products), lands within that spread, not
    within 1e-12.
    """
    sc = load_scenario("osprey", {"controller": {"name": "mackunis2009"}})
    rec0 = table_7_2_runs("mackunis2009")[0]
    tiny = simulate(sc.plant, sc.controller, sc.reference, np.full(sc.plant.n, 1e-300), sc.options)
    cols = table_7_2_batched("mackunis2009")[0]
    ref = dict((k, v) for k, _, v in _table_7_2_cells(cols, rec0))
    moved = {k: abs(v - ref[k]) / abs(ref[k]) for k, _, v in _table_7_2_cells(cols, tiny)}
    assert moved["rms_error.roll_rate"] > 0.01  # the single-run engine's own sensitivity
    spread = max(moved.values())
    for label, got, val in _table_7_2_cells(cols, rec0):
        assert abs(got - val) <= 2.0 * spread * abs(val), (label, got, val, spread)


def test_ctrl_c_stops_reproduce_inside_the_batched_robustness_study(tmp_path):
    """SIGINT while the batched study runs (the tick after each chunk checks it): exit 130, report incomplete."""
    import json
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "report"
    cmd = [sys.executable, "-m", "risefly.cli", "reproduce", "--only", "beyond-robustness-osprey", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=sigint_as_in_a_terminal)  # fmt: skip
    time.sleep(5.0)  # inside the study: 70,000 runs take minutes
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert time.perf_counter() - t0 < 60.0  # stopped at a chunk's end, not at the study's
    assert not out.exists()
    summary = json.loads((tmp_path / "report.incomplete" / "summary.json").read_text())
    assert summary["complete"] is False
