import numpy as np
import pytest

from risefly.errors import InputError
from risefly.metrics import average_metrics, compute_metrics
from risefly.record import SimulationRecord


def _record(e, u, dt=0.5):
    N = e.shape[0]
    return SimulationRecord(
        t=np.arange(N) * dt,
        x=np.zeros((N, 1)),
        x_m=np.zeros((N, 1)),
        y=e,
        y_m=np.zeros_like(e),
        u=u,
        u_cmd=u,
        dt=dt,
        states=("s",),
        inputs=("a", "b"),
        outputs=("p", "q"),
    )


def test_metrics_by_hand():
    e = np.array([[1.0, 0.0], [-1.0, 2.0], [3.0, 0.0], [1.0, 2.0]])
    u = np.array([[2.0, 0.0], [2.0, 1.0], [2.0, 0.0], [2.0, 1.0]])
    rec = _record(e, u, dt=2.0)  # t = 0, 2, 4, 6: the last 5 s are t = 2, 4, 6
    m = compute_metrics(rec, Q=[1.0, 2.0], R=[1.0, 1.0])
    assert m.rms_error["p"] == pytest.approx(np.sqrt((1 + 1 + 9 + 1) / 4))
    assert m.std_error["p"] == pytest.approx(np.std([1.0, -1.0, 3.0, 1.0]))
    assert m.ss_error["p"] == pytest.approx((1 + 3 + 1) / 3)
    assert m.mse["q"] == pytest.approx(8 / 4)
    assert m.rms_input["a"] == pytest.approx(2.0) and m.std_input["a"] == pytest.approx(0.0)
    J = 0.5 * 2.0 * (np.sum(e[:, 0] ** 2) + 2 * np.sum(e[:, 1] ** 2) + np.sum(u**2))
    assert m.J == pytest.approx(J)
    assert m.mse_mean == pytest.approx(np.mean(e**2))


def test_average_and_bad_weights():
    e = np.ones((3, 2))
    m1 = compute_metrics(_record(e, e))
    m2 = compute_metrics(_record(3 * e, e))
    assert average_metrics([m1, m2]).rms_error["p"] == pytest.approx(2.0)
    with pytest.raises(InputError, match="positive definite"):
        compute_metrics(_record(e, e), Q=[[1.0, 2.0], [2.0, 1.0]])


def test_metrics_with_full_weights_and_strided_columns_match_their_definitions():
    rng = np.random.default_rng(7)
    block = rng.normal(size=(500, 9)) + [0, 0, 5.0, 0, 0, 0, 3.0, 0, 0]  # columns with an offset mean
    y, u = block[:, 1:3], block[:, 5:7]  # strided views, as the engine's record columns are
    rec = _record(y, u, dt=0.01)
    G = rng.normal(size=(2, 2))
    Q, R = G @ G.T + np.eye(2), [[2.0, 0.5], [0.5, 1.0]]
    m = compute_metrics(rec, Q=Q, R=R)
    J = 0.5 * 0.01 * (np.einsum("ki,ij,kj->", y, Q, y) + np.einsum("ki,ij,kj->", u, np.array(R), u))
    assert m.J == pytest.approx(J, rel=1e-12)
    assert m.std_error["p"] == pytest.approx(np.std(y[:, 0]), rel=1e-12)
    assert m.std_input["a"] == pytest.approx(np.std(u[:, 0]), rel=1e-12)
    assert m.ss_error["q"] == pytest.approx(np.mean(np.abs(y[-500:, 1])), rel=1e-12)  # 5 s window > 5 s record
    assert compute_metrics(_record(np.ascontiguousarray(y), np.ascontiguousarray(u), dt=0.01), Q=Q, R=R) == m


@pytest.mark.parametrize("N", [1, 3, 4, 255, 257, 1030])  # the block's four-sample runs and remainders
def test_steady_state_window_is_the_samples_of_its_last_seconds(N):
    rng = np.random.default_rng(N)
    e, u = rng.normal(size=(N, 2)), rng.normal(size=(N, 2))
    rec = _record(e, u, dt=0.01)
    for window in (0.0, 0.004, 0.05, 1.0, 100.0):
        tail = rec.t >= rec.t[-1] - window + 0.005
        want = np.mean(np.abs(e[tail]), axis=0) if tail.any() else np.abs(e[-1])  # none: the last sample
        m = compute_metrics(rec, ss_window=window)
        assert [m.ss_error["p"], m.ss_error["q"]] == pytest.approx(want, rel=1e-13), (N, window)
        assert m.std_error["q"] == pytest.approx(np.std(e[:, 1]), rel=1e-12, abs=1e-15)
