"""The compilable pieces of f(x, t) in (2.1): elementary nonlinear terms and the 1-cos gust (2.9).

Each piece is data (a function code, indices, coefficients), so the compiled engine can integrate
it and a scenario file can declare it; :class:`risefly.models.plant.Plant` holds a tuple of them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from risefly.errors import InputError
from risefly.validation import as_vector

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
