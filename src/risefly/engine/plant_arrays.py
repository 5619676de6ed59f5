"""A plant packed as the flat arrays the compiled loop consumes (the engine's view of a Plant)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from risefly.errors import InputError
from risefly.models.nonlinear import NONLINEAR_FUNCTIONS
from risefly.models.plant import Plant


class CompiledPlant(NamedTuple):
    """Flat arrays of a plant, in the form the compiled engine consumes."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    nl_state: np.ndarray
    nl_of: np.ndarray
    nl_function: np.ndarray
    nl_coefficient: np.ndarray
    gust_vector: np.ndarray
    gust_params: np.ndarray  # [enabled, U_ds, H, V0, onset, velocity_state, airspeed_offset]


def plant_arrays(plant: Plant) -> CompiledPlant:
    """Flat arrays of ``plant`` for the compiled engine (raises if it has a Python ``extra_f``)."""
    if plant.extra_f is not None:
        raise InputError(
            f"{plant.name}: a Python extra_f cannot run in the compiled engine; express f with "
            "NonlinearTerm pieces or use risefly.engine.simulate_python"
        )
    # the nonlinear terms and the gust are frozen dataclasses: their arrays are built once per plant
    # (33 us a call, measured; A, B and C stay the plant's own arrays). Not marked read-only: numba
    # types a read-only array apart, and every loop would compile twice
    derived = plant.__dict__.get("_engine_arrays")
    if derived is None:
        g = plant.gust
        gust_params = np.zeros(7)
        gust_vec = np.zeros(plant.n)
        if g is not None:
            gust_params[:] = [1.0, g.U_ds, g.H, g.V0, g.onset, g.velocity_state, g.airspeed_offset]
            gust_vec = np.asarray(g.vector, dtype=float).copy()
        terms = plant.nonlinear
        derived = (
            np.array([t.state for t in terms], dtype=np.int64),
            np.array([t.of for t in terms], dtype=np.int64),
            np.array([NONLINEAR_FUNCTIONS[t.function] for t in terms], dtype=np.int64),
            np.array([t.coefficient for t in terms], dtype=float),
            gust_vec,
            gust_params,
        )
        plant.__dict__["_engine_arrays"] = derived
    return CompiledPlant(plant.A, plant.B, plant.C, *derived)
