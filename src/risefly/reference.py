"""Reference models (3.1): x_m' = A_m x_m + B_m u_m,  y_m = C x_m, with the plant's own C.

Built in: the Osprey model (3.27) and the twin-rotor model (3.32). For a user plant that brings no
A_m, :func:`first_order_reference` builds the documented default: each output follows its command
through a first-order lag of bandwidth omega [rad/s], by A_m = -omega I_n and B_m = omega C^+
(C^+ the pseudo-inverse), so that y_m' = -omega y_m + omega r exactly when C has full row rank.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from risefly.errors import InputError
from risefly.models.osprey import osprey_reference_matrices
from risefly.models.plant import Plant
from risefly.models.twin_rotor import twin_rotor_reference_matrices
from risefly.signals import FromCallable, Signal, Sum, sample_signals, signal_from_spec
from risefly.validation import as_matrix, as_vector


def _calls_user_code(signal: Signal) -> bool:
    """Whether evaluating ``signal`` runs a user function (whose values may change between calls)."""
    if isinstance(signal, FromCallable):
        return True
    if isinstance(signal, Sum):
        return any(_calls_user_code(t) for t in signal.terms)
    return type(signal).__module__ != Signal.__module__  # a user's own Signal subclass


@dataclass(frozen=True)
class ReferenceModel:
    """A stable reference model driven by bounded inputs u_m(t), eq. (3.1).

    Eigenvalues of A_m on the imaginary axis are accepted (the twin-rotor model (3.32) has one at 0).

    Parameters
    ----------
    A_m : ndarray, shape (n, n)
    B_m : ndarray, shape (n, q)
    inputs : tuple of Signal, length q
        u_m(t), one signal per column of B_m.
    x_m0 : ndarray, shape (n,)
        Initial reference state (the thesis uses 0).
    name : str
    """

    A_m: np.ndarray
    B_m: np.ndarray
    inputs: tuple[Signal, ...]
    x_m0: np.ndarray
    name: str = "reference"

    def __post_init__(self) -> None:
        A_m = as_matrix(self.A_m, "reference A_m")
        n = A_m.shape[0]
        if A_m.shape != (n, n):
            raise InputError(f"reference A_m must be square, got {A_m.shape[0]}x{A_m.shape[1]}")
        B_m = as_matrix(self.B_m, "reference B_m", (n, None))
        if len(self.inputs) != B_m.shape[1]:
            raise InputError(f"reference: {len(self.inputs)} input signal(s) for B_m with {B_m.shape[1]} columns")
        # (3.1) asks for a Hurwitz A_m, but the thesis' own twin-rotor model (3.32) has an eigenvalue
        # at 0 (the angle integrates the rate it tracks). Decision: reject only unstable models.
        eig = np.linalg.eigvals(A_m)
        if np.any(eig.real > 1e-9):
            raise InputError(
                f"reference A_m must be stable (3.1); it has an eigenvalue with real part {eig.real.max():g}"
            )
        object.__setattr__(self, "A_m", A_m)
        object.__setattr__(self, "B_m", B_m)
        object.__setattr__(self, "x_m0", as_vector(self.x_m0, "reference x_m0", n))

    @property
    def n(self) -> int:
        """Reference state dimension (equals the plant's)."""
        return self.A_m.shape[0]

    def sample_inputs(self, t: np.ndarray) -> np.ndarray:
        """u_m at the times ``t``: shape (len(t), q)."""
        return sample_signals(self.inputs, t)

    def sample_grid(self, first: int, last: int, step: float) -> np.ndarray:
        """u_m at the times ``k step`` for k = first..last, shape (last - first + 1, q); do not modify it.

        The last table is kept (one per reference model): a study or a tuner runs the same
        reference on the same grid again and again, and sampling 10 s at 1 ms is most of
        ``simulate()``'s own cost (0.27 of 0.3 ms, measured). Not for a user function
        (:class:`risefly.signals.FromCallable`), which may change between calls.
        """
        key = (int(first), int(last), float(step))
        cached = self.__dict__.get("_grid")
        if cached is not None and cached[0] == key:
            return cached[1]
        table = self.sample_inputs(np.arange(first, last + 1) * step)
        if not any(_calls_user_code(s) for s in self.inputs):
            object.__setattr__(self, "_grid", (key, table))
        return table

    def check_plant(self, plant: Plant) -> None:
        """Raise if this reference cannot drive ``plant`` (state dimensions must agree, y_m = C x_m)."""
        if self.n != plant.n:
            raise InputError(
                f"reference model has {self.n} states but plant {plant.name} has {plant.n}: y_m = C x_m "
                "needs the same state dimension"
            )


def signals_from_specs(specs: Sequence[object] | None, count: int, where: str) -> tuple[Signal, ...]:
    """One signal per reference input from scenario specs (zeros when ``specs`` is None)."""
    if specs is None:
        return tuple(signal_from_spec(0.0) for _ in range(count))
    if len(specs) != count:
        raise InputError(f"{where}: {len(specs)} signal(s) given, expected {count} (one per reference input)")
    return tuple(signal_from_spec(s, f"{where} entry {i + 1}") for i, s in enumerate(specs))


def builtin_reference(name: str, u_m: Sequence[object] | None = None, x_m0: object = 0.0) -> ReferenceModel:
    """The thesis' reference models: ``osprey`` (3.27) or ``twin_rotor`` (3.32).

    Parameters
    ----------
    name : str
    u_m : sequence of signal specs, optional
        One per reference input (see :func:`risefly.signals.signal_from_spec`); zeros if omitted.
    x_m0 : float or array_like
        Initial reference state.
    """
    table = {"osprey": osprey_reference_matrices, "twin_rotor": twin_rotor_reference_matrices}
    if name not in table:
        raise InputError(f"unknown reference model {name!r}; use one of {', '.join(table)} or give A_m and B_m")
    A_m, B_m = table[name]()
    return ReferenceModel(
        A_m, B_m, signals_from_specs(u_m, B_m.shape[1], "reference.u_m"), as_vector(x_m0, "x_m0", A_m.shape[0]), name
    )


def first_order_reference(
    plant: Plant, bandwidth: float | Sequence[float] = 2.0, commands: Sequence[object] | None = None, x_m0: object = 0.0
) -> ReferenceModel:
    """Default reference for a plant without A_m: a first-order lag per output.

    Parameters
    ----------
    plant : Plant
    bandwidth : float
        Lag bandwidth omega [rad/s] (a single value: A_m = -omega I_n must be one scalar so that
        C A_m = A_m' C holds for every output).
    commands : sequence of signal specs, optional
        The commanded output r_i(t) per output.
    x_m0 : float or array_like
    """
    omega = as_vector(bandwidth, "reference bandwidth")
    if omega.size != 1 or omega[0] <= 0:
        raise InputError("reference bandwidth must be one positive number [rad/s]")
    if np.linalg.matrix_rank(plant.C) < plant.p:
        raise InputError(f"plant {plant.name}: C must have full row rank for the first-order reference")
    A_m = -omega[0] * np.eye(plant.n)
    B_m = omega[0] * np.linalg.pinv(plant.C)
    return ReferenceModel(
        A_m,
        B_m,
        signals_from_specs(commands, plant.p, "reference.commands"),
        as_vector(x_m0, "x_m0", plant.n),
        "first_order",
    )
