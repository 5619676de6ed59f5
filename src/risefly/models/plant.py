"""The uncertain plant of the thesis, eq. (2.1): x' = A x + f(x, t) + B u,  y = C x.

A plant carries names and units for its states, inputs and outputs, a nonlinear term f made of
compilable pieces (so the compiled engine can integrate it), an optional 1-cos gust (2.9), and
optionally an arbitrary Python callable ``extra_f(x, t)`` (only the pure-Python loop runs that).

Controllers of the robust family never see A, B or f: the engine hands them y, y_m and the sign
matrix D only. The plant is what the *simulator* integrates.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from risefly.errors import InputError
from risefly.validation import as_matrix, as_vector, check_names

#: Functions a compiled nonlinear term may apply to one state (code used by the engine kernel).
NONLINEAR_FUNCTIONS: dict[str, int] = {"identity": 0, "sin": 1, "cos": 2, "tanh": 3, "square": 4, "cube": 5}
_NUMPY_FUNCTIONS: dict[int, Callable[[Any], Any]] = {
    0: lambda v: v,
    1: np.sin,
    2: np.cos,
    3: np.tanh,
    4: lambda v: v * v,
    5: lambda v: v * v * v,
}


@dataclass(frozen=True)
class NonlinearTerm:
    """One term of f(x): ``x'[state] += coefficient * function(x[of])``.

    Parameters
    ----------
    state : int
        Index of the state derivative that receives the term.
    of : int
        Index of the state the function is applied to.
    function : str
        One of ``identity, sin, cos, tanh, square, cube``.
    coefficient : float
        Multiplier.
    """

    state: int
    of: int
    function: str
    coefficient: float

    def __post_init__(self) -> None:
        if self.function not in NONLINEAR_FUNCTIONS:
            raise InputError(
                f"nonlinear term function {self.function!r} is unknown; use one of {', '.join(NONLINEAR_FUNCTIONS)}"
            )
        if not math.isfinite(self.coefficient):
            raise InputError("nonlinear term coefficient must be finite")


@dataclass(frozen=True)
class Gust:
    """The 1-cos discrete gust of eq. (2.9) (FAR 25.341 shape).

    ``g(x) = (1/V0) (U_ds/2) [1 - cos(pi d_g / H)] * vector`` for 0 <= d_g <= 2H and 0 outside,
    with d_g = integral of the airspeed V from the gust onset (d_g < 0 before the onset).

    Decisions (the thesis leaves them open): the onset time defaults to 1.0 s; the airspeed is
    ``V = airspeed_offset + x[velocity_state]`` with ``airspeed_offset = V0`` because the Osprey's
    velocity state is a perturbation about its 25 m/s trim.

    Parameters
    ----------
    vector : array_like, shape (n,)
        Direction of the gust effect on x' ([-11.1, 7.2, 37.4, 0, 0...] for the Osprey).
    U_ds, H, V0 : float
        Design gust velocity [m/s], gust gradient distance [m], entry airspeed [m/s].
    onset : float
        Time [s] at which the aircraft enters the gust.
    velocity_state : int
        Index of the velocity state used in the distance integral.
    airspeed_offset : float
        Added to that state to give the airspeed V.
    """

    vector: np.ndarray
    U_ds: float = 10.12
    H: float = 15.24
    V0: float = 25.0
    onset: float = 1.0
    velocity_state: int = 0
    airspeed_offset: float = 25.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "vector", as_vector(self.vector, "gust vector"))
        for key in ("U_ds", "H", "V0", "onset", "airspeed_offset"):
            if not math.isfinite(float(getattr(self, key))):
                raise InputError(f"gust {key} must be finite")
        if self.H <= 0 or self.V0 <= 0:
            raise InputError("gust H and V0 must be positive")

    def shape(self, d_g: np.ndarray | float) -> np.ndarray | float:
        """The scalar factor (1/V0)(U_ds/2)(1 - cos(pi d_g/H)) on 0 <= d_g <= 2H, else 0."""
        d = np.asarray(d_g, dtype=float)
        inside = (d >= 0.0) & (d <= 2.0 * self.H)
        val = (self.U_ds / (2.0 * self.V0)) * (1.0 - np.cos(np.pi * d / self.H)) * inside
        return val if val.ndim else float(val)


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
    _compiled: list = field(default_factory=list, repr=False, compare=False)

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
                raise InputError(f"{self.name}: nonlinear term refers to a state outside 1..{n}")
        if self.gust is not None:
            if self.gust.vector.size != n:
                raise InputError(f"{self.name}: gust vector has {self.gust.vector.size} entries, expected {n}")
            if not 0 <= self.gust.velocity_state < n:
                raise InputError(f"{self.name}: gust velocity_state outside 1..{n}")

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

    @property
    def omega(self) -> np.ndarray:
        """The high-frequency gain Omega = C B of (3.5)."""
        return self.C @ self.B

    def state_index(self, name: str) -> int:
        """Index of a state by name (one-line error naming the valid names otherwise)."""
        return _index(self.states, name, f"{self.name} state")

    def output_index(self, name: str) -> int:
        """Index of an output by name."""
        return _index(self.outputs, name, f"{self.name} output")

    def input_index(self, name: str) -> int:
        """Index of an input by name."""
        return _index(self.inputs, name, f"{self.name} input")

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

    def compiled(self) -> CompiledPlant:
        """Flat arrays for the compiled engine (cached; raises if ``extra_f`` is set)."""
        if self.extra_f is not None:
            raise InputError(
                f"{self.name}: a Python extra_f cannot run in the compiled engine; express f with "
                "NonlinearTerm pieces or use risefly.engine.simulate_python"
            )
        if not self._compiled:
            g = self.gust
            gust_params = np.zeros(7)
            gust_vec = np.zeros(self.n)
            if g is not None:
                gust_params[:] = [1.0, g.U_ds, g.H, g.V0, g.onset, g.velocity_state, g.airspeed_offset]
                gust_vec = np.asarray(g.vector, dtype=float)
            self._compiled.append(
                CompiledPlant(
                    self.A,
                    self.B,
                    self.C,
                    np.array([t.state for t in self.nonlinear], dtype=np.int64),
                    np.array([t.of for t in self.nonlinear], dtype=np.int64),
                    np.array([NONLINEAR_FUNCTIONS[t.function] for t in self.nonlinear], dtype=np.int64),
                    np.array([t.coefficient for t in self.nonlinear], dtype=float),
                    gust_vec,
                    gust_params,
                )
            )
        return self._compiled[0]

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
        return cls(A=np.asarray(sys.A), B=np.asarray(sys.B), C=np.asarray(sys.C), name=name, **labels, **kwargs)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], name: str = "plant") -> Plant:
        """Build a plant from parsed TOML data (see ``README.md``, "Your own plant").

        Keys: ``A``, ``B``, ``C`` (lists of rows), ``states``, ``inputs``, ``outputs`` (names),
        optional ``state_units``/``input_units``/``output_units``, ``name``, ``[[nonlinear]]``
        tables (``state``, ``of``, ``function``, ``coefficient``) and a ``[gust]`` table.
        """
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
            where = f"plant {name}: nonlinear[{i}]"
            if not isinstance(raw, Mapping) or not {"state", "of", "function", "coefficient"} <= set(raw):
                raise InputError(f"{where} needs state, of, function and coefficient")
            terms.append(
                NonlinearTerm(
                    _index(state_names, raw["state"], f"{where} state"),
                    _index(state_names, raw["of"], f"{where} of"),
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
                g["velocity_state"] = _index(state_names, g["velocity_state"], f"plant {name}: gust velocity_state")
            try:
                gust = Gust(**g)
            except TypeError as exc:
                raise InputError(f"plant {name}: bad gust table ({exc})") from None
        if data:
            raise InputError(f"plant {name}: unknown key(s) {', '.join(sorted(data))}")
        return cls(
            A=A,
            B=B,
            C=C,
            states=state_names,
            inputs=inputs,
            outputs=outputs,
            nonlinear=tuple(terms),
            gust=gust,
            name=name,
            **units,
        )


def _index(names: tuple[str, ...], name: object, what: str) -> int:
    if isinstance(name, int) and not isinstance(name, bool):
        if 0 <= name < len(names):
            return name
        raise InputError(f"{what}: index {name} out of range 0..{len(names) - 1}")
    try:
        return names.index(str(name))
    except ValueError:
        raise InputError(f"{what}: unknown name {name!r}; known: {', '.join(names)}") from None


def _replace(plant: Plant, **changes: Any) -> Plant:
    fields = {k: getattr(plant, k) for k in plant.__dataclass_fields__ if k != "_compiled"}
    fields.update(changes)
    return Plant(**fields)
