"""The emulator's plant and sensor model, in process (the served protocol is tested over ptys elsewhere)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from risefly.rig.config import load_rig
from risefly.rig.emulator import PlantModel


def test_plant_integrates_the_model_with_a_held_command():
    scen, rig = load_rig("twin_rotor_rig")
    model = PlantModel(scen, rig, 1e-4)
    model.set_command((2.0, -3.0))
    model.advance_to(0.5)
    plant = scen.plant
    ref = solve_ivp(
        lambda t, x: plant.A @ x + plant.B @ np.array([2.0, -3.0]), (0, 0.5), np.zeros(4), rtol=1e-10, atol=1e-12
    )
    assert abs(model.t - 0.5) < 1e-9
    assert np.allclose(model.x, ref.y[:, -1], rtol=1e-7, atol=1e-9)


def test_sensor_noise_and_quantisation():
    scen, rig = load_rig("twin_rotor_rig")
    model = PlantModel(scen, rig, 1e-4)
    model.x[:] = [0.0, 1.234567, 0.0, -0.5]
    samples = np.array([model.sample() for _ in range(2000)])
    q = np.array(rig.emulator.quantisation)
    assert np.allclose(samples / q, np.round(samples / q), atol=1e-9)  # encoder counts
    assert np.allclose(samples.mean(axis=0), [1.234567, -0.5], atol=3e-3)
    assert np.allclose(samples.std(axis=0), rig.emulator.noise, rtol=0.15)


def test_fan_disturbance_pushes_its_state():
    scen, rig = load_rig("twin_rotor_rig")
    from dataclasses import replace

    rig = replace(rig, emulator=replace(rig.emulator, fan=replace(rig.emulator.fan, amplitude=5.0, onset=0.0)))
    model = PlantModel(scen, rig, 1e-4)
    for k in range(100):
        model.update_fan(k * 0.01, 0.01)
        model.advance_to((k + 1) * 0.01)
    assert model.x[3] > 0.05  # yaw rate driven by the fan with the motors at rest


def test_serving_runs_without_the_garbage_collector_and_restores_it(tmp_path):
    """A device has no GC pause: a full collection with numba loaded outlasts the host's silent-link limit."""
    import gc

    from risefly.rig.emulator import Emulator

    scen, rig = load_rig("twin_rotor_rig")
    emu = Emulator(scen, rig, record=str(tmp_path / "rec.jsonl"))  # no link: samples are taken, not sent
    seen = []
    event = emu.rec.event

    def spy(**fields):
        seen.append((gc.isenabled(), gc.get_freeze_count() > 0))
        event(**fields)

    emu.rec.event = spy
    assert gc.isenabled()
    emu.serve(duration=0.05)
    assert seen and all(s == (False, True) for s in seen[:-1]), seen[:5]  # every event inside the loop
    assert gc.isenabled() and gc.get_freeze_count() == 0
