"""The ``[true_plant]`` scenario table: the plant flown differs from the one the controller is designed on.

A Monte Carlo run designs the controller on the nominal model and flies a drawn one; its replay
scenario (written by :mod:`risefly.montecarlo.report`) carries the drawn matrices here, so
``risefly simulate`` builds the controller exactly as the sweep did and integrates the drawn plant::

    [true_plant]
    A = [[...], ...]     # optional, n x n
    B = [[...], ...]     # optional, n x m
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from risefly.errors import InputError
from risefly.validation import as_matrix


def apply_true_plant(spec: Any, plant: Any) -> Any:
    """The plant with A and/or B from a ``[true_plant]`` table (``plant`` itself when ``spec`` is None)."""
    if spec is None:
        return plant
    if not isinstance(spec, Mapping):
        raise InputError("[true_plant] must be a table with A and/or B")
    unknown = set(spec) - {"A", "B"}
    if unknown:
        raise InputError(f"[true_plant]: unknown key(s) {', '.join(sorted(unknown))}; known: A, B")
    A = as_matrix(spec["A"], "true_plant.A", (plant.n, plant.n)) if "A" in spec else None
    B = as_matrix(spec["B"], "true_plant.B", (plant.n, plant.m)) if "B" in spec else None
    return plant.with_matrices(A, B)
