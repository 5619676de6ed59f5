"""The declared layouts are the one source of truth of every controller's vectors."""

import numpy as np
import pytest

from risefly.controllers import CONTROLLERS, Controller, RobustController
from risefly.controllers.layout import Field, Layout
from risefly.scenario import load_scenario

NAMES = list(CONTROLLERS)


def _controller(name, plant="osprey"):
    return load_scenario(plant, {"controller": {"name": name}}).controller


@pytest.mark.parametrize("plant", ["osprey", "twin_rotor"])
@pytest.mark.parametrize("name", NAMES)
def test_layout_sizes_and_round_trip(name, plant):
    ctrl = _controller(name, plant)
    dims = ctrl.dims()
    params = ctrl.params()
    assert params.shape == (ctrl.param_layout.size(dims),)
    assert ctrl.initial_state().shape == (ctrl.state_layout.size(dims),)
    P = ctrl.param_layout.unpack(params, dims)
    assert np.array_equal(ctrl.param_layout.pack(dims, P._asdict()), params)
    # a state after some samples, every field non-trivial: unpack and pack give it back
    ctrl.reset(1e-3)
    rng = np.random.default_rng(1)
    n = ctrl.dims().get("n", 1)
    for k in range(5):
        ref = rng.normal(size=3 * n)
        ctrl.step(k * 1e-3, rng.normal(size=ctrl.m), rng.normal(size=ctrl.m), x_m=ref[:n], x_m_dot=ref[n : 2 * n],
                  x_m_ddot=ref[2 * n :], x=rng.normal(size=n))  # fmt: skip
    state = ctrl.state
    S = ctrl.state_layout.unpack(state, dims)
    assert np.array_equal(ctrl.state_layout.pack(dims, S._asdict()), state)
    assert S.started[0] == 1.0


@pytest.mark.parametrize("name", NAMES)
def test_compiled_offsets_agree_with_python_slices(name):
    ctrl = _controller(name)
    dims = ctrl.dims()
    for layout, vec in ((ctrl.param_layout, ctrl.params()), (ctrl.state_layout, ctrl.initial_state())):
        at = layout.index_function()(vec, *[dims[d] for d in layout.dims])
        slices = layout.slices(dims)
        assert at._fields == tuple(f.name for f in layout.fields)
        for f in layout.fields:
            assert getattr(at, f.name) == (dims[f.name] if f.dim else slices[f.name].start), f.name


def test_kernel_writes_the_named_fields():
    ctrl = RobustController(D=[1.0, -1.0], K=[10.0, 20.0], beta=[3.0, 4.0], Lambda=[2.0, 0.5])
    ctrl.reset(0.01)
    ctrl.step(0.0, y=[0.5, -0.2], y_m=[0.0, 0.0])
    S = ctrl.state_fields()
    assert np.array_equal(S.e0, [0.5, -0.2])
    assert np.allclose(S.int_e, [0.005, -0.002]) and np.allclose(S.Pi, [0.03, -0.04])


def test_registry_refuses_a_duplicate_kind():
    with pytest.raises(TypeError, match="kind 1 is already used by robust"):

        class Copycat(RobustController):
            name = "copycat"
            kind = 1

    assert "copycat" not in CONTROLLERS


def test_registry_holds_every_controller_once_by_kind():
    kinds = [cls.kind for cls in CONTROLLERS.values()]
    assert kinds == sorted(set(kinds))
    assert all(issubclass(cls, Controller) and cls.kernel is not None for cls in CONTROLLERS.values())


def test_layout_refuses_bad_declarations():
    with pytest.raises(ValueError, match="repeated"):
        Layout("x", [Field("a"), Field("a")], mutable=False)
    with pytest.raises(ValueError, match="integer expression"):
        Layout("x", [Field("a", "m**2")], mutable=False)
    with pytest.raises(ValueError, match="used before"):
        Layout("x", [Field("a", "k"), Field("k", dim=True)], mutable=False)
    L = Layout("x", [Field("a", "m")], mutable=False)
    with pytest.raises(ValueError, match="has 3 entries, its size is 2"):
        L.pack({"m": 2}, {"a": [1, 2, 3]})
