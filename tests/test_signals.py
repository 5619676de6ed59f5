import numpy as np
import pytest

from risefly.errors import InputError
from risefly.signals import Chirp, Constant, Doublet, FromCallable, Pulse, Sine, Step, signal_from_spec


def test_step_and_pulse_conventions():
    t = np.array([1.999, 2.0, 3.999, 4.0])
    assert Step(2.0, 2.0)(t).tolist() == [0.0, 2.0, 2.0, 2.0]
    assert Pulse(0.2, 2.0, 4.0)(t).tolist() == [0.0, 0.2, 0.2, 0.0]


def test_doublet_is_zero_mean():
    t = np.arange(0, 10, 1e-3)
    d = Doublet(1.0, 2.0, 1.5)(t)
    assert d.max() == 1.0 and d.min() == -1.0
    assert abs(d.sum()) <= 1.0
    assert d[t < 2].max() == 0 and d[t >= 5].max() == 0


def test_sine_window_uses_absolute_time():
    t = np.array([5.9, 6.0, 7.0, 10.0])
    s = Sine(0.2, 1.0, start=6.0, stop=10.0)(t)
    assert s[0] == 0.0 and s[3] == 0.0
    assert s[1] == pytest.approx(0.2 * np.sin(6.0)) and s[2] == pytest.approx(0.2 * np.sin(7.0))


def test_chirp_frequency_rises():
    t = np.arange(0, 10, 1e-4)
    c = Chirp(1.0, 0.5, 3.0, 0.0, 10.0)(t)
    crossings = np.flatnonzero(np.diff(np.signbit(c)))
    first, last = np.diff(crossings[:5]).mean(), np.diff(crossings[-5:]).mean()
    assert last < first / 2


def test_sum_and_spec_parsing():
    sig = signal_from_spec([{"type": "constant", "value": 3.0}, {"type": "step", "amplitude": 1, "time": 1}])
    assert sig(np.array([0.0, 2.0])).tolist() == [3.0, 4.0]
    assert (Constant(1.0) + Step(1.0, 0.0))(np.array([0.5])).tolist() == [2.0]
    assert signal_from_spec(2.5)(np.array([7.0])).tolist() == [2.5]


def test_callable_scalar_and_vector():
    assert FromCallable(np.cos)(np.array([0.0])).tolist() == [1.0]
    scalar_only = FromCallable(lambda t: 1.0 if t > 1 else 0.0)
    assert scalar_only(np.array([0.0, 2.0])).tolist() == [0.0, 1.0]


@pytest.mark.parametrize(
    "spec, msg",
    [
        ({"type": "square"}, "unknown signal type"),
        ({"type": "step", "amp": 1}, "no field"),
        ({"type": "step", "time": "x"}, "must be a number"),
        (float("nan"), "finite"),
        ("abc", "expected"),
    ],
)
def test_bad_specs(spec, msg):
    with pytest.raises(InputError, match=msg):
        signal_from_spec(spec)


def test_reference_grid_is_cached_for_built_in_signals_only():
    from risefly.reference import ReferenceModel

    A, B = -np.eye(2), np.eye(2)
    ref = ReferenceModel(A, B, (Sine(amplitude=2.0, omega=0.2), Step(amplitude=1.0, time=0.5)), np.zeros(2))
    first = ref.sample_grid(3, 1000, 1e-3)
    np.testing.assert_array_equal(first, ref.sample_inputs(np.arange(3, 1001) * 1e-3))
    assert ref.sample_grid(3, 1000, 1e-3) is first  # the same grid again: not sampled again
    assert ref.sample_grid(0, 1000, 1e-3).shape == (1001, 2)  # another grid: sampled
    calls = []

    def user(t):
        calls.append(1)
        return np.full(np.shape(t), float(len(calls)))

    live = ReferenceModel(A, B, (Sine(amplitude=1.0, omega=0.1), FromCallable(user)), np.zeros(2))
    a = live.sample_grid(0, 10, 0.1)
    b = live.sample_grid(0, 10, 0.1)
    assert b is not a and b[0, 1] == a[0, 1] + 1  # a user function runs every time: it may change
