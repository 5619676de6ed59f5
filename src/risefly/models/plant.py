"""The uncertain plant of the thesis, eq. (2.1): x' = A x + f(x, t) + B u,  y = C x.

A plant carries names and units for its states, inputs and outputs, a nonlinear term f made of
compilable pieces (so the compiled engine can integrate it), an optional 1-cos gust (2.9), and
optionally an arbitrary Python callable ``extra_f(x, t)`` (only the pure-Python loop runs that).

Controllers of the robust family never see A, B or f: the engine hands them y, y_m and the sign
matrix D only. The plant is what the *simulator* integrates.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from risefly.errors import InputError
from risefly.models.nonlinear import _NUMPY_FUNCTIONS, NONLINEAR_FUNCTIONS, Gust, NonlinearTerm
from risefly.models.plant_data import name_index, plant_fields_from_mapping, plant_fields_from_statespace
from risefly.validation import as_matrix, check_names

__all__ = ["Gust", "NonlinearTerm", "Plant"]


@dataclass(frozen=True)
class Plant:
    """An uncertain aircraft model (2.1) with named, unit-annotated signals.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
        ``p`` must equal ``m`` for the SDU-based controllers (square CB).
    states, inputs, outputs : sequence of str
        Signal names.
    state_units, input_units, output_units : sequence of str, optional
        Units, one per signal (``""`` if unknown).
    nonlinear : sequence of NonlinearTerm
        Compilable part of f(x, t).
    gust : Gust, optional
        1-cos gust, part of f(x, t).
    extra_f : callable, optional
        Arbitrary ``f(x, t) -> array (n,)`` added to x'; only the pure-Python loop can run it.
    subsystems : tuple of (state indices, output indices)
        Structural knowledge "these outputs depend only on these states" (the thesis' decoupled
        longitudinal/lateral assumption); used to size the adaptive regressor. Empty: none known.
    name : str
        Plant name.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    state_units: tuple[str, ...] = ()
    input_units: tuple[str, ...] = ()
    output_units: tuple[str, ...] = ()
    nonlinear: tuple[NonlinearTerm, ...] = ()
    gust: Gust | None = None
    extra_f: Callable[[np.ndarray, float], np.ndarray] | None = None
    subsystems: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...] = ()
    name: str = "plant"

    def __post_init__(self) -> None:
        A = as_matrix(self.A, f"{self.name}: A")
        n = A.shape[0]
        if A.shape != (n, n):
            raise InputError(f"{self.name}: A must be square, got {A.shape[0]}x{A.shape[1]}")
        B = as_matrix(self.B, f"{self.name}: B", (n, None))
        C = as_matrix(self.C, f"{self.name}: C", (None, n))
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        m, p = B.shape[1], C.shape[0]
        object.__setattr__(self, "states", check_names(self.states, f"{self.name}: state", n))
        object.__setattr__(self, "inputs", check_names(self.inputs, f"{self.name}: input", m))
        object.__setattr__(self, "outputs", check_names(self.outputs, f"{self.name}: output", p))
        for attr, count in (("state_units", n), ("input_units", m), ("output_units", p)):
            units = tuple(getattr(self, attr)) or ("",) * count
            if len(units) != count:
                raise InputError(f"{self.name}: {attr} has {len(units)} entries, expected {count}")
            object.__setattr__(self, attr, tuple(str(u) for u in units))
        for term in self.nonlinear:
            if not (0 <= term.state < n and 0 <= term.of < n):
                raise InputError(f"{self.name}: a nonlinear term's state index is outside 0..{n - 1} (0-based)")
        if self.gust is not None:
            if self.gust.vector.size != n:
                raise InputError(f"{self.name}: gust vector has {self.gust.vector.size} entries, expected {n}")
            if not 0 <= self.gust.velocity_state < n:
                raise InputError(f"{self.name}: gust velocity_state index is outside 0..{n - 1} (0-based)")

    # -- sizes ------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.B.shape[1]

    @property
    def p(self) -> int:
        """Number of outputs."""
        return self.C.shape[0]

    @cached_property
    def omega(self) -> np.ndarray:
        """The high-frequency gain Omega = C B of (3.5) (computed once: the plant is frozen)."""
        return self.C @ self.B

    def state_index(self, name: str) -> int:
        """Index of a state by name (one-line error naming the valid names otherwise)."""
        return name_index(self.states, name, f"{self.name} state")

    def output_index(self, name: str) -> int:
        """Index of an output by name."""
        return name_index(self.outputs, name, f"{self.name} output")

    def input_index(self, name: str) -> int:
        """Index of an input by name."""
        return name_index(self.inputs, name, f"{self.name} input")

    # -- dynamics (NumPy; the compiled engine has its own copy of the same arithmetic) ---------
    def f(self, x: np.ndarray, t: float, d_g: float = -1.0) -> np.ndarray:
        """The nonlinear term f(x, t) of (2.1), (2.8)-(2.9).

        Parameters
        ----------
        x : ndarray, shape (n,)
        t : float
        d_g : float
            Distance penetrated into the gust (negative before the onset).
        """
        out = np.zeros(self.n)
        for term in self.nonlinear:
            out[term.state] += term.coefficient * _NUMPY_FUNCTIONS[NONLINEAR_FUNCTIONS[term.function]](x[term.of])
        if self.gust is not None:
            out += self.gust.shape(d_g) * self.gust.vector
        if self.extra_f is not None:
            out += np.asarray(self.extra_f(x, t), dtype=float)
        return out

    def derivative(self, x: np.ndarray, u: np.ndarray, t: float, d_g: float = -1.0) -> np.ndarray:
        """X' = A x + f(x, t) + B u, eq. (2.1)."""
        return self.A @ x + self.f(x, t, d_g) + self.B @ u

    def airspeed(self, x: np.ndarray) -> float:
        """Airspeed V used by the gust distance integral (0 when the plant has no gust)."""
        if self.gust is None:
            return 0.0
        return self.gust.airspeed_offset + float(x[self.gust.velocity_state])

    def output_state_pairs(self) -> list[tuple[int, int]]:
        """(output j, state k) pairs where (C A)_{jk} may be non-zero, ordered by k then j.

        From :attr:`subsystems` when given (structure, not values), else every pair.
        """
        if not self.subsystems:
            return [(j, k) for k in range(self.n) for j in range(self.p)]
        pairs = [(j, k) for states, outs in self.subsystems for k in states for j in outs]
        return sorted(pairs, key=lambda jk: (jk[1], jk[0]))

    def with_gust(self, gust: Gust | None) -> Plant:
        """A copy of this plant with another gust (``None`` removes it)."""
        return _replace(self, gust=gust)

    def with_subsystems(self, subsystems: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...]) -> Plant:
        """A copy with declared decoupled subsystems (state indices, output indices) each."""
        return _replace(self, subsystems=subsystems)

    def with_matrices(self, A: np.ndarray | None = None, B: np.ndarray | None = None) -> Plant:
        """A copy with perturbed A and/or B (for robustness studies); names and f are kept."""
        return _replace(self, A=self.A if A is None else A, B=self.B if B is None else B)

    # -- construction from user data ----------------------------------------------------------
    @classmethod
    def from_statespace(cls, sys: Any, name: str = "statespace", **kwargs: Any) -> Plant:
        """Build a plant from a python-control ``StateSpace`` (continuous time, D = 0).

        Parameters
        ----------
        sys : control.StateSpace
            Its state/input/output labels become the signal names.
        name : str
            Plant name.
        **kwargs
            Further :class:`Plant` fields (units, ``nonlinear``, ``gust``, ``extra_f``).
        """
        return cls(**plant_fields_from_statespace(sys, name, **kwargs))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], name: str = "plant") -> Plant:
        """Build a plant from parsed TOML data (see ``README.md``, "Your own plant").

        Keys: ``A``, ``B``, ``C`` (lists of rows), ``states``, ``inputs``, ``outputs`` (names),
        optional ``state_units``/``input_units``/``output_units``, ``name``, ``[[nonlinear]]``
        tables (``state``, ``of``, ``function``, ``coefficient``) and a ``[gust]`` table.
        """
        return cls(**plant_fields_from_mapping(data, name))


def _replace(plant: Plant, **changes: Any) -> Plant:
    fields = {k: getattr(plant, k) for k in plant.__dataclass_fields__}
    fields.update(changes)
    return Plant(**fields)
