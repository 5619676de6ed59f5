"""The thesis' controller family: regressor derivation, tracking, what each reads, bad gains."""

import numpy as np
import pytest

from risefly.controllers import (
    NeuralRobustController,
    RobustAdaptiveController,
    RobustOptimalController,
    registry,
)
from risefly.controllers.adaptive import regressor_features, regressor_matrix, regressor_paths, true_parameters
from risefly.engine import simulate
from risefly.errors import InputError
from risefly.models import Plant, osprey, twin_rotor
from risefly.scenario import load_scenario
from risefly.sdu import sdu_decomposition

FAMILY = ["robust", "robust_optimal", "robust_adaptive", "nn_robust"]
ALL = list(registry.flyable())  # every controller but the tuning law


def _n_ad(plant, xm_dot, xm_ddot):
    # (5.15) with x_m'' = A_m x_m' + B_m u_m':  N_ad = M [(C A) x_m' - C x_m'']
    S, _, _ = sdu_decomposition(plant.omega)
    return np.linalg.solve(S, plant.C @ plant.A @ xm_dot - plant.C @ xm_ddot)


@pytest.mark.parametrize("plant_fn, p", [(osprey, 300), (twin_rotor, 18)])
def test_regressor_sizes_match_thesis(plant_fn, p):
    plant = plant_fn()
    q = plant.m + len(plant.output_state_pairs())
    assert len(regressor_paths(plant.m)) * q == p


def _random_plant(seed, signs):
    rng = np.random.default_rng(seed)
    n, m = 5, 3
    C = np.zeros((m, n))
    C[np.arange(m), [0, 2, 4]] = 1.0
    L = np.tril(rng.normal(size=(m, m)), -1) + np.eye(m)
    Uu = np.triu(rng.normal(size=(m, m)), 1) + np.eye(m)
    Om = L @ np.diag(np.array(signs) * rng.uniform(0.5, 2, m)) @ Uu
    B = np.linalg.pinv(C) @ Om + rng.normal(size=(n, m)) * np.array([0, 1, 0, 1, 0])[:, None]
    A = rng.normal(size=(n, n))
    return Plant(A=A, B=B, C=C, states=[f"x{i}" for i in range(n)], inputs=["a", "b", "c"], outputs=["p", "q", "r"])


@pytest.mark.parametrize(
    "plant",
    [osprey(), twin_rotor(), _random_plant(1, [1, -1, 1]), _random_plant(2, [-1, -1, 1])],
    ids=["osprey", "twin_rotor", "random-D!=I", "random-D!=I-2"],
)
def test_regressor_satisfies_5_6(plant):
    # (5.6) with psi_hat = psi: Y psi + D (U - I) D Y psi = N_ad, for known matrices and any signals
    S, D, U = sdu_decomposition(plant.omega)
    psi = true_parameters(plant)
    rng = np.random.default_rng(0)
    for _ in range(5):
        xm_dot, xm_ddot = rng.normal(size=plant.n), rng.normal(size=plant.n)
        sigma = regressor_features(plant.C, plant.output_state_pairs(), xm_dot, xm_ddot)
        Ypsi = regressor_matrix(sigma, plant.m) @ psi
        lhs = Ypsi + np.diag(D) @ (U - np.eye(plant.m)) @ np.diag(D) @ Ypsi
        np.testing.assert_allclose(lhs, _n_ad(plant, xm_dot, xm_ddot), rtol=1e-9, atol=1e-9)


def test_structure_that_misses_a_pair_breaks_5_6():
    plant = osprey()
    CA = plant.C @ plant.A
    pairs = plant.output_state_pairs()
    drop = next(i for i, (j, k) in enumerate(pairs) if CA[j, k] != 0.0)
    pairs = pairs[:drop] + pairs[drop + 1 :]  # miss one non-zero (C A) entry
    rng = np.random.default_rng(3)
    xm_dot, xm_ddot = rng.normal(size=8), rng.normal(size=8)
    Ypsi = regressor_matrix(regressor_features(plant.C, pairs, xm_dot, xm_ddot), 4) @ true_parameters(plant, pairs)
    _, D, U = sdu_decomposition(plant.omega)
    lhs = Ypsi + np.diag(D) @ (U - np.eye(4)) @ np.diag(D) @ Ypsi
    assert not np.allclose(lhs, _n_ad(plant, xm_dot, xm_ddot))


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("scenario", ["osprey", "twin_rotor"])
def test_each_controller_tracks(name, scenario):
    sc = load_scenario(scenario, {"controller": {"name": name}})
    rec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    assert rec.ok
    late = rec.t >= rec.t[-1] - 2.0
    early = rec.t < 0.2
    # a PID cannot follow a moving reference exactly: it gets a looser (5 %) bound than the rest (2 %)
    share = 0.05 if name == "pid" else 0.02
    for j in range(rec.e.shape[1]):
        assert np.abs(rec.e[late, j]).max() < share * max(np.abs(rec.e[early, j]).max(), 0.05) + 1e-3


def test_adaptive_estimate_moves_and_stays_in_the_box():
    sc = load_scenario("osprey", {"controller": {"name": "robust_adaptive", "bound": 0.5}})
    ctrl = sc.controller
    ctrl.reset(sc.options.dt)
    rec = simulate(sc.plant, ctrl, sc.reference, sc.x0, sc.options)
    assert rec.ok
    # step the same controller from Python over the recorded signals to read its estimate
    ref = sc.reference
    ctrl.reset(sc.options.dt)
    um = ref.sample_inputs(rec.t)
    for k in range(2000):
        xm = rec.x_m[k]
        xmd = ref.A_m @ xm + ref.B_m @ um[k]
        xmdd = ref.A_m @ xmd + ref.B_m @ (um[k] - um[max(k - 1, 0)]) / sc.options.dt
        ctrl.step(rec.t[k], rec.y[k], rec.y_m[k], x_m=xm, x_m_dot=xmd, x_m_ddot=xmdd)
    est = ctrl.estimate()
    assert est.shape == (300,) and np.abs(est).max() <= 0.5 + 1e-12 and np.abs(est).max() > 0.0


@pytest.mark.parametrize("cls_name", ["robust_optimal", "robust_adaptive", "nn_robust"])
def test_family_never_reads_the_plant_state(cls_name):
    sc = load_scenario("twin_rotor", {"controller": {"name": cls_name}})
    a, b = sc.controller, load_scenario("twin_rotor", {"controller": {"name": cls_name}}).controller
    assert "x" not in a.reads
    a.reset(1e-3)
    b.reset(1e-3)
    rng = np.random.default_rng(1)
    for k in range(100):
        y, ym, xm, xd, xdd = (rng.normal(size=s) for s in (2, 2, 4, 4, 4))
        ua = a.step(k * 1e-3, y, ym, x_m=xm, x_m_dot=xd, x_m_ddot=xdd)
        ub = b.step(k * 1e-3, y, ym, x_m=xm, x_m_dot=xd, x_m_ddot=xdd, x=np.full(4, np.nan))
        assert np.array_equal(ua, ub) and np.all(np.isfinite(ua))


def test_network_activation_is_tanh_to_float64_accuracy():
    # tanh_fast replaces libm tanh in the network's features (6.11) so that they vectorise; it
    # must be tanh: absolute and relative error against np.tanh, tiny arguments, saturation, signs
    from numba import njit

    from risefly.controllers.learning import tanh_fast

    @njit(error_model="numpy")
    def apply(v, out):
        for i in range(v.shape[0]):
            out[i] = tanh_fast(v[i])

    tiny = np.geomspace(1e-300, 1.0, 20001)
    v = np.concatenate([np.linspace(-25.0, 25.0, 500001), tiny, -tiny, [0.0, 19.0, -19.0, 1e300, np.inf, -np.inf]])
    out = np.empty_like(v)
    apply(v, out)
    exact = np.tanh(v)
    assert np.max(np.abs(out - exact)) <= 2.3e-16
    nonzero = exact != 0.0
    assert np.max(np.abs(out - exact)[nonzero] / np.abs(exact[nonzero])) <= 4.5e-16
    assert np.array_equal(np.sign(out), np.sign(exact))


def test_adaptive_needs_reference_signals():
    c = RobustAdaptiveController(D=[1, 1], K=1, beta=1, Lambda=1, C=np.eye(2, 4), pairs=[(0, 0)])
    c.reset(1e-3)
    with pytest.raises(InputError, match="x_m_ddot"):
        c.step(0.0, [0.0, 0.0], [0.0, 0.0])


def test_optimal_adds_minus_D_Rinv_e():
    kw = {"D": [1.0, -1.0], "K": 2.0, "beta": 1.0, "Lambda": 1.0}
    from risefly.controllers import RobustController

    r, o = RobustController(**kw), RobustOptimalController(R=[[2.0, 0.5], [0.5, 1.0]], **kw)
    r.reset(0.01)
    o.reset(0.01)
    for k, e in enumerate(([0.1, -0.2], [0.3, 0.1], [-0.2, 0.4])):
        ur, uo = r.step(0.01 * k, e, [0, 0]), o.step(0.01 * k, e, [0, 0])
        expected = ur - np.array([1.0, -1.0]) * (np.linalg.inv([[2.0, 0.5], [0.5, 1.0]]) @ np.array(e))
        np.testing.assert_allclose(uo, expected)


@pytest.mark.parametrize(
    "ctor, msg",
    [
        (lambda: RobustOptimalController(D=[1, 1], K=1, beta=1, Lambda=1, R=[[1.0, 2.0], [0.0, 1.0]]), "symmetric"),
        (
            lambda: RobustOptimalController(D=[1, 1], K=1, beta=1, Lambda=1, R=[[1.0, 2.0], [2.0, 1.0]]),
            "positive definite",
        ),
        (
            lambda: RobustAdaptiveController(D=[1], K=1, beta=1, Lambda=1, C=[[1.0, 0.0]], pairs=[(0, 0)], Gamma=-2.0),
            "Gamma must be positive definite",
        ),
        (
            lambda: RobustAdaptiveController(
                D=[1], K=1, beta=1, Lambda=1, C=[[1.0, 0.0]], pairs=[(0, 0)], Gamma=[[1.0, 0.1], [0.1, 1.0]]
            ),
            "diagonal",
        ),
        (lambda: NeuralRobustController(D=[1], K=1, beta=1, Lambda=1, n=2, k_n=0.0), "k_n"),
    ],
)
def test_bad_family_gains(ctor, msg):
    with pytest.raises(InputError, match=msg):
        ctor()


def test_table_7_2_family_columns_within_15_percent(thesis_tables):
    from risefly.thesis import table_7_2_comparison

    tab = thesis_tables["table_7_2"]
    for name in ("robust_optimal", "robust_adaptive", "nn_robust"):
        rows = [r for r in table_7_2_comparison(tab, name) if not r["metric"].startswith("avg. max SS")]
        assert len(rows) == 16
        worst = max(rows, key=lambda r: abs(r["deviation_pct"]))
        assert abs(worst["deviation_pct"]) <= 15.0, (name, worst)


def test_no_scalar_mackunis_gains_reproduce_its_column(thesis_tables):
    # README: the thesis states no gains for its MacKunis column; no scalar gain set of the grid
    # brings all 16 RMS/std cells within 10 %, and the shipped defaults are not the grid's best
    from risefly.controllers.mackunis import MacKunis2009Controller
    from risefly.thesis import MACKUNIS_GRID, mackunis_gain_grid

    grid = mackunis_gain_grid(thesis_tables["table_7_2"])
    assert len(grid) > 100  # most combinations keep all five runs bounded
    assert all(len(r["deviation_pct"]) == 16 for r in grid)
    assert grid[0]["worst_pct"] > 10.0
    assert [r["worst_pct"] for r in grid] == sorted(r["worst_pct"] for r in grid)
    defaults = {k: float(np.ravel(getattr(MacKunis2009Controller(np.eye(4), 8), k))[0]) for k in MACKUNIS_GRID}
    best = grid[0]["gains"]
    assert defaults != best
    ours = next(r for r in grid if r["gains"] == {**defaults, "Gamma_A": 1.0})
    assert ours["worst_pct"] > grid[0]["worst_pct"]


def test_only_the_oracle_reads_the_plant_state():
    from risefly.controllers import CONTROLLERS

    assert [name for name, cls in CONTROLLERS.items() if "x" in cls.reads] == ["lqr"]


def test_lqr_oracle_uses_true_state():
    sc = load_scenario("twin_rotor", {"controller": {"name": "lqr"}})
    c = sc.controller
    c.reset(1e-3)
    args = dict(x_m=np.zeros(4), x_m_dot=np.zeros(4), x_m_ddot=np.zeros(4))
    u1 = c.step(0.0, [0.0, 0.0], [0.0, 0.0], x=np.array([1.0, 0.0, 0.0, 0.0]), **args)
    c.reset(1e-3)
    u2 = c.step(0.0, [0.0, 0.0], [0.0, 0.0], x=np.array([0.0, 0.0, 0.0, 0.0]), **args)
    assert not np.allclose(u1, u2)  # same y, different x: it reads x
    with pytest.raises(InputError, match="plant state x"):
        c.step(0.0, [0.0, 0.0], [0.0, 0.0], **args)


def test_mackunis_input_matrix_estimate_errors():
    def run(scale):
        sc = load_scenario("osprey", {"controller": {"name": "mackunis2009", "mackunis2009": {"B_scale": scale}}})
        return simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)

    nominal, off3x, wrong_sign = run(1.0), run([1.0, 1.0, 1.0, 3.0]), run([1.0, 1.0, 1.0, -1.0])
    assert nominal.ok and off3x.ok
    # a 3x error in the rudder effectiveness is absorbed by the Sgn/integral terms ...
    assert np.sqrt(np.mean(off3x.e**2)) < 1.1 * np.sqrt(np.mean(nominal.e**2))
    # ... a wrong sign is not (the same knowledge the robust family needs: D)
    assert wrong_sign.status == "diverged"


def test_pid_anti_windup_limits_integrator():
    from risefly.controllers import PIDController

    c = PIDController(D=[1.0], Kp=1.0, Ki=10.0, u_max=0.5, i_max=10.0)
    c.reset(0.01)
    for k in range(500):
        u = c.step(0.01 * k, [0.0], [1.0])  # persistent error, output pinned at the limit
    assert u[0] == pytest.approx(0.5)
    integ = c._state[1]
    assert integ < 1.0  # frozen while saturated, not wound up to 10 * 5 = 50
