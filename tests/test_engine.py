import numpy as np
import pytest

from risefly.actuators import osprey_limits
from risefly.controllers import CONTROLLERS, RobustController
from risefly.disturbances import Disturbance
from risefly.engine import SimOptions, simulate, simulate_python
from risefly.errors import InputError
from risefly.metrics import compute_metrics
from risefly.models import osprey
from risefly.scenario import load_scenario
from risefly.sdu import sdu_decomposition


def _run_both(sc, options):
    a = simulate(sc.plant, sc.controller, sc.reference, sc.x0, options)
    b = simulate_python(sc.plant, sc.controller, sc.reference, sc.x0, options)
    return a, b


@pytest.mark.parametrize(
    "options",
    [
        SimOptions(horizon=2.0),
        SimOptions(horizon=2.0, integrator="rk4", substeps=2),
        SimOptions(
            horizon=2.0, limits=osprey_limits(), disturbance=Disturbance(np.eye(8)[6] * 20.0, start=0.5, stop=1.0)
        ),
    ],
    ids=["euler", "rk4-substeps", "limits+disturbance"],
)
def test_compiled_engine_matches_python_loop(osprey_scenario, options):
    # gust onset inside the horizon so that the gust path is exercised too
    sc = load_scenario("osprey", {"gust": {"onset": 0.2}})
    a, b = _run_both(sc, options)
    assert a.ok and b.ok and a.t.shape == b.t.shape
    for name in ("x", "x_m", "y", "y_m", "u", "u_cmd"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9, err_msg=name)


def test_gust_changes_the_response():
    with_gust = load_scenario("osprey", {"gust": {"onset": 0.2}, "horizon": 2.0})
    without = load_scenario("osprey", {"gust": {"enabled": False}, "horizon": 2.0})
    ra = simulate(with_gust.plant, with_gust.controller, with_gust.reference, with_gust.x0, with_gust.options)
    rb = simulate(without.plant, without.controller, without.reference, without.x0, without.options)
    q = ra.outputs.index("pitch_rate")
    window = (ra.t > 0.2) & (ra.t < 1.6)
    assert np.abs(ra.u[window, 0] - rb.u[window, 0]).max() > 1.0  # elevator works against the gust
    assert np.abs(ra.e[:, q]).max() < 0.5


def test_deterministic(osprey_scenario):
    sc = osprey_scenario
    a = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    b = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)


def test_rk4_converges_to_fine_euler():
    sc = load_scenario("twin_rotor", {"horizon": 2.0})
    coarse = simulate(sc.plant, sc.controller, sc.reference, sc.x0, SimOptions(horizon=2.0, dt=1e-3))
    rk = simulate(sc.plant, sc.controller, sc.reference, sc.x0, SimOptions(horizon=2.0, dt=1e-3, integrator="rk4"))
    fine = simulate(sc.plant, sc.controller, sc.reference, sc.x0, SimOptions(horizon=2.0, dt=1e-3, substeps=64))
    # same controller samples, the plant integrated ever more exactly: RK4 is far closer to the fine run
    err_euler = np.abs(coarse.y - fine.y).max()
    err_rk4 = np.abs(rk.y - fine.y).max()
    assert err_rk4 < err_euler / 10


def test_limits_are_respected(osprey_scenario):
    sc = osprey_scenario
    lim = osprey_limits()
    rec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, SimOptions(limits=lim))
    assert np.all(np.abs(rec.u) <= lim.saturation + 1e-12)
    assert np.all(np.abs(rec.u_dot) <= lim.rate + 1e-9)
    assert np.abs(rec.u_cmd - rec.u).max() > 1.0  # the limits were active


def test_zero_order_hold_between_samples():
    # u is held over [t_k, t_k + dt): with many substeps, one sample of the linear twin rotor must equal
    # the exact ZOH discretisation x_{k+1} = Phi x_k + Gamma u_k (expm of the augmented matrix).
    from scipy.linalg import expm

    sc = load_scenario("twin_rotor", {"horizon": 0.2})
    dt = 0.01
    rec = simulate(
        sc.plant, sc.controller, sc.reference, sc.x0, SimOptions(horizon=0.2, dt=dt, integrator="rk4", substeps=20)
    )
    A, B = sc.plant.A, sc.plant.B
    n, m = B.shape
    M = expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
    Phi, Gamma = M[:n, :n], M[:n, n:]
    for k in range(rec.t.size - 1):
        np.testing.assert_allclose(rec.x[k + 1], Phi @ rec.x[k] + Gamma @ rec.u[k], rtol=1e-9, atol=1e-11)


def test_record_y_is_C_x(osprey_scenario):
    sc = osprey_scenario
    rec = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    np.testing.assert_allclose(rec.y, rec.x @ sc.plant.C.T, atol=1e-12)
    np.testing.assert_allclose(rec.y_m, rec.x_m @ sc.plant.C.T, atol=1e-12)


def _flipped_elevator():
    base = osprey()
    B = base.B.copy()
    B[:, base.input_index("elevator")] *= -1.0  # positive elevator pitches the nose down
    return base.with_matrices(B=B)


def test_D_not_identity_closed_loop(osprey_scenario):
    plant = _flipped_elevator()
    D = sdu_decomposition(plant.omega).D
    assert D.tolist() == [-1.0, 1.0, 1.0, 1.0]
    sc = osprey_scenario
    g = sc.controller.gains()
    ctrl = RobustController(D=D, **g)
    rec = simulate(plant, ctrl, sc.reference, sc.x0, sc.options)
    ref = simulate(sc.plant, sc.controller, sc.reference, sc.x0, sc.options)
    assert rec.ok
    m, m_ref = compute_metrics(rec), compute_metrics(ref)
    for name in rec.outputs:
        assert m.rms_error[name] == pytest.approx(m_ref.rms_error[name], rel=1e-6)
    # the elevator command is mirrored
    assert np.allclose(rec.u[:, 0], -ref.u[:, 0])


def test_wrong_D_diverges_with_partial_record(osprey_scenario):
    sc = osprey_scenario
    ctrl = RobustController(D=[1.0, 1.0, 1.0, 1.0], **sc.controller.gains())
    rec = simulate(_flipped_elevator(), ctrl, sc.reference, sc.x0, sc.options)
    assert rec.status == "diverged"
    assert "diverged at t = " in rec.failure and ("state" in rec.failure or "input" in rec.failure)
    assert 1 < rec.t.size < sc.options.n_steps + 1
    assert np.all(np.isfinite(rec.x)) and rec.x.shape == (rec.t.size, 8)


def test_non_finite_initial_state_rejected(osprey_scenario):
    sc = osprey_scenario
    with pytest.raises(InputError, match="NaN"):
        simulate(sc.plant, sc.controller, sc.reference, np.full(8, np.nan), sc.options)
    with pytest.raises(InputError, match="8"):
        simulate(sc.plant, sc.controller, sc.reference, np.zeros(3), sc.options)


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        ({"dt": 0.0}, "dt"),
        ({"horizon": -1.0}, "horizon"),
        ({"integrator": "rk45"}, "integrator"),
        ({"substeps": 0}, "substeps"),
    ],
)
def test_bad_options(kwargs, msg):
    with pytest.raises(InputError, match=msg):
        SimOptions(**kwargs)


def test_user_callable_extra_f_runs_in_python_loop():
    sc = load_scenario("twin_rotor", {"horizon": 1.0})
    plant = sc.plant.with_matrices()
    from dataclasses import replace

    bumped = replace(plant, extra_f=lambda x, t: np.array([0.0, 5.0, 0.0, 0.0]))
    with pytest.raises(InputError, match="simulate_python"):
        simulate(bumped, sc.controller, sc.reference, sc.x0, sc.options)
    rec = simulate_python(bumped, sc.controller, sc.reference, sc.x0, sc.options)
    base = simulate_python(plant, sc.controller, sc.reference, sc.x0, sc.options)
    assert rec.ok and not np.allclose(rec.u, base.u)


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_compiled_engine_matches_python_loop_for_every_controller(name):
    # the compiled loop and the Python-stepped protocol must agree for controllers that read the
    # reference signals (x_m, x_m', x_m'') and the plant state too
    sc = load_scenario("osprey", {"controller": {"name": name}, "gust": {"onset": 0.2}})
    options = SimOptions(horizon=1.0, integrator="rk4")
    a, b = _run_both(sc, options)
    assert a.ok and b.ok
    for field in ("x", "u"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=1e-8, atol=1e-8, err_msg=field)
    # the compiled loop works on a copy of the controller state and must hand the final one back
    sa, sb = a.meta["controller_state"], b.meta["controller_state"]
    assert np.any(sa != sc.controller.initial_state())
    np.testing.assert_allclose(sa, sb, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_reference_state_is_the_same_when_its_first_stage_is_reused(integrator):
    # controllers that read x_m' hand it to the integrator's first stage; the reference model's
    # trajectory must not depend on which controller runs (substeps = 2: only substep 0 reuses it)
    options = SimOptions(horizon=2.0, integrator=integrator, substeps=2)
    runs = {}
    for name in ("robust", "nn_robust", "lqr"):
        sc = load_scenario("osprey", {"controller": {"name": name}})
        runs[name] = simulate(sc.plant, sc.controller, sc.reference, sc.x0, options)
    assert np.any(runs["robust"].x_m != 0.0)
    for name in ("nn_robust", "lqr"):
        np.testing.assert_allclose(runs[name].x_m, runs["robust"].x_m, rtol=0, atol=1e-13, err_msg=name)
