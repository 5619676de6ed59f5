"""Reading a plant from user data: parsed TOML mappings and python-control ``StateSpace`` objects.

Each function returns the keyword arguments of :class:`risefly.models.plant.Plant` (which
validates them); names may be given wherever an index is expected.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from risefly.errors import InputError
from risefly.models.nonlinear import Gust, NonlinearTerm
from risefly.validation import as_matrix, check_names


def name_index(names: tuple[str, ...], name: object, what: str) -> int:
    """Index of ``name`` in ``names``; an int is taken as a 0-based index (one-line error otherwise)."""
    if isinstance(name, int) and not isinstance(name, bool):
        if 0 <= name < len(names):
            return name
        raise InputError(f"{what}: index {name} out of range 0..{len(names) - 1} (0-based); or give the name")
    try:
        return names.index(str(name))
    except ValueError:
        raise InputError(f"{what}: unknown name {name!r}; known: {', '.join(names)}") from None


def plant_fields_from_statespace(sys: Any, name: str, **kwargs: Any) -> dict[str, Any]:
    """Plant fields from a continuous-time python-control ``StateSpace`` with D = 0."""
    if not all(hasattr(sys, a) for a in ("A", "B", "C", "D")):
        raise InputError("from_statespace needs a python-control StateSpace (with A, B, C, D)")
    if getattr(sys, "dt", 0) not in (0, None):
        raise InputError("the plant StateSpace must be continuous-time (dt = 0)")
    if np.any(np.asarray(sys.D) != 0):
        raise InputError("the plant must have y = C x (D = 0); move the feedthrough into the model")
    labels = {
        "states": list(getattr(sys, "state_labels", [])) or [f"x{i + 1}" for i in range(sys.nstates)],
        "inputs": list(getattr(sys, "input_labels", [])) or [f"u{i + 1}" for i in range(sys.ninputs)],
        "outputs": list(getattr(sys, "output_labels", [])) or [f"y{i + 1}" for i in range(sys.noutputs)],
    }
    labels.update({k: kwargs.pop(k) for k in ("states", "inputs", "outputs") if k in kwargs})
    return {"A": np.asarray(sys.A), "B": np.asarray(sys.B), "C": np.asarray(sys.C), "name": name, **labels, **kwargs}


def plant_fields_from_mapping(data: Mapping[str, Any], name: str = "plant") -> dict[str, Any]:
    """Plant fields from parsed TOML data (keys: see :meth:`risefly.models.plant.Plant.from_mapping`)."""
    data = dict(data)
    name = str(data.pop("name", name))
    for key in ("A", "B", "C"):
        if key not in data:
            raise InputError(f"plant {name}: missing matrix {key}")
    A = as_matrix(data.pop("A"), f"plant {name}: A")
    n = A.shape[0]
    if A.shape[1] != n:
        raise InputError(f"plant {name}: A must be square, got {A.shape[0]}x{A.shape[1]}")
    B = as_matrix(data.pop("B"), f"plant {name}: B", (n, None))
    C = as_matrix(data.pop("C"), f"plant {name}: C", (None, n))
    states = data.pop("states", [f"x{i + 1}" for i in range(n)])
    inputs = data.pop("inputs", [f"u{i + 1}" for i in range(B.shape[1])])
    outputs = data.pop("outputs", [f"y{i + 1}" for i in range(C.shape[0])])
    units = {k: data.pop(k) for k in ("state_units", "input_units", "output_units") if k in data}
    state_names = check_names(states, f"plant {name}: state", n)
    terms = []
    for i, raw in enumerate(data.pop("nonlinear", [])):
        where = f"plant {name}: nonlinear term {i + 1}"
        if not isinstance(raw, Mapping) or not {"state", "of", "function", "coefficient"} <= set(raw):
            raise InputError(f"{where} needs state, of, function and coefficient")
        terms.append(
            NonlinearTerm(
                name_index(state_names, raw["state"], f"{where} state"),
                name_index(state_names, raw["of"], f"{where} of"),
                str(raw["function"]),
                float(raw["coefficient"]),
            )
        )
    gust = None
    if "gust" in data:
        g = dict(data.pop("gust"))
        if "vector" not in g:
            raise InputError(f"plant {name}: gust needs a vector (one entry per state)")
        if "velocity_state" in g:
            g["velocity_state"] = name_index(state_names, g["velocity_state"], f"plant {name}: gust velocity_state")
        try:
            gust = Gust(**g)
        except TypeError as exc:
            raise InputError(f"plant {name}: bad gust table ({exc})") from None
    if data:
        raise InputError(f"plant {name}: unknown key(s) {', '.join(sorted(data))}")
    return {
        "A": A,
        "B": B,
        "C": C,
        "states": state_names,
        "inputs": inputs,
        "outputs": outputs,
        "nonlinear": tuple(terms),
        "gust": gust,
        "name": name,
        **units,
    }
