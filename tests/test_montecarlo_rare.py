"""Subset simulation: exact on analytic cases, and in agreement with plain Monte Carlo on the Osprey."""

import json

import numpy as np
import pytest
from scipy.special import ndtr

from risefly.cli import main
from risefly.montecarlo.rare import subset_simulation
from risefly.montecarlo.stats import failure_intervals
from risefly.montecarlo.sweep import Sweep, SweepSpec
from risefly.scenario import read_scenario
from risefly.tuning import write_scenario


@pytest.mark.parametrize("beta", [3.09, 4.75])
def test_subset_simulation_analytic(beta):
    # a linear limit state in 10 dimensions: P = Phi(-beta), 1e-3 and 1e-6; 20 independent estimates
    a = np.ones(10) / np.sqrt(10.0)
    exact = ndtr(-beta)
    runs = [subset_simulation(lambda Z: Z @ a - beta, 10, n=2000, p0=0.1, seed=s) for s in range(20)]
    p = np.array([r.p for r in runs])
    assert abs(p.mean() / exact - 1.0) < 3.0 * p.std() / p.mean() / np.sqrt(p.size)  # unbiased
    covered = np.mean([r.interval[0] <= exact <= r.interval[1] for r in runs])
    assert covered >= 0.75  # the level-sum c.o.v. ignores inter-level correlation: measured 87-90 %
    assert np.mean([r.cov for r in runs]) == pytest.approx(p.std() / p.mean(), rel=0.5)
    plain = (1.0 - exact) / (exact * (p.std() / p.mean()) ** 2)  # plain sampling runs for the same c.o.v.
    assert max(r.evaluations for r in runs) < plain / 3


def test_subset_simulation_agrees_with_plain_monte_carlo(tmp_path, capsys):
    data, _ = read_scenario("osprey_montecarlo")
    data["horizon"] = 2.0
    data["requirement"] = {"no_divergence": True, "worst_relative_rms_error": 0.055}  # p about 1e-3 at 2 s
    path = tmp_path / "rare.toml"
    write_scenario(data, path)
    sweep = Sweep(SweepSpec(str(path), draws=20000, chunk_size=10000))
    failures = sum(
        int(np.sum(~sweep.evaluate(sweep.model.values(sweep.chunk_normals(c)), 2)["passed"])) for c in range(2)
    )
    mc = failure_intervals(failures, 20000)
    assert 5e-4 < mc["p_hat"] < 5e-3  # the validation case is in the 1e-3..1e-4 decade as intended
    code = main(["montecarlo", str(path), "--method", "subset", "--level-size", "2000", "--json"])
    assert code == 0
    sub = json.loads(capsys.readouterr().out)["controllers"]["robust"]
    lo, hi = sub["interval_95"]
    cp_lo, cp_hi = mc["clopper_pearson"]
    assert lo <= cp_hi and cp_lo <= hi, (sub, mc)  # the two intervals overlap
    sd = np.hypot(np.sqrt(mc["p_hat"] * (1 - mc["p_hat"]) / 20000), sub["p"] * sub["cov"])
    assert abs(sub["p"] - mc["p_hat"]) < 3.0 * sd  # and the estimates differ by less than 3 combined sd
    plain = (1.0 - sub["p"]) / (sub["p"] * sub["cov"] ** 2)  # plain sampling runs for the same c.o.v.
    assert sub["evaluations"] < plain / 2
