"""One controller protocol for the compiled engine, Python-stepped plants and real-time loops.

A controller is a pair: a compiled kernel ``step(params, state, t, dt, e, y, y_m, ref, x, u_out)``
(``ref`` = [x_m, x_m', x_m''] of the reference model, or empty) that is allocation-free and
writes u into ``u_out``, and a Python object that owns the
parameter vector and the state vector. The engine calls the kernel inside its compiled loop; the
Python object's :meth:`Controller.step` calls the *same* kernel one sample at a time, so a JSBSim
aircraft or a hardware rig sees exactly the arithmetic the simulations were run with.

The kernel receives every signal any controller of the family may use; each kernel reads only what
its equations allow (the robust family reads e only, never x or plant matrices), which the tests
check by passing NaN for the signals a controller must not read.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np

from risefly.controllers import registry
from risefly.controllers.dispatch import kind_tag, step_once
from risefly.controllers.layout import Layout
from risefly.errors import InputError
from risefly.sdu import sdu_decomposition
from risefly.validation import as_vector, positive_scalar


class Controller(ABC):
    """Base class of all risefly controllers.

    A subclass declares ``name``, ``kind`` (risefly's own laws only; the registry assigns every
    other law's), its compiled ``kernel``, its ``param_layout`` and ``state_layout``
    (:mod:`risefly.controllers.layout`: the only place its vectors' fields are named and sized),
    and implements :meth:`dims` and
    :meth:`param_values`. Defining the class registers it (:mod:`risefly.controllers.registry`):
    the CLI, the engine, the flight and rig loops and the tests find it there.

    Parameters
    ----------
    m : int
        Number of outputs = number of inputs.
    """

    name: ClassVar[str] = "controller"
    kind: ClassVar[int] = 0
    #: True for the thesis' robust family, which shares K, beta, Lambda between its members.
    shares_family_gains: ClassVar[bool] = False
    #: Whether the kernel reads x_m'' (the engine skips computing it otherwise).
    reads_second_derivative: ClassVar[bool] = False
    #: Signals the kernel reads besides e (documentation and tests): subset of {"y", "y_m", "x_m", "x"}.
    reads: ClassVar[frozenset[str]] = frozenset()
    #: Whether it can fly a black-box plant (JSBSim aircraft, a rig): false for a tuning law.
    flyable: ClassVar[bool] = True
    #: Whether its batched lanes ask for the machine's widest vectors (:func:`risefly.jit.wide_vectors`):
    #: measured per law, as the lane count was (false where 512-bit lanes ran slower).
    wide_lanes: ClassVar[bool] = True
    #: The compiled kernel ``step(params, state, t, dt, e, y, y_m, ref, x, u)``.
    kernel: ClassVar[Any] = None
    #: Fields of :meth:`params` and of the state vector.
    param_layout: ClassVar[Layout]
    state_layout: ClassVar[Layout]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "kernel" in cls.__dict__ or "kind" in cls.__dict__:  # a law of its own, not an intermediate base
            registry.register(cls)

    def __init__(self, m: int) -> None:
        if m < 1:
            raise InputError("a controller needs at least one output")
        self.m = int(m)
        self._state: np.ndarray | None = None
        self._dt = 0.0
        self._u = np.zeros(self.m)

    @abstractmethod
    def dims(self) -> dict[str, int]:
        """The dimensions the layouts are sized by (``m`` and whatever else they use)."""

    @abstractmethod
    def param_values(self) -> dict[str, Any]:
        """The value of every field of :attr:`param_layout`."""

    def params(self) -> np.ndarray:
        """The flat float64 parameter vector the kernel reads (packed by :attr:`param_layout`)."""
        return self.param_layout.pack(self.dims(), self.param_values())

    def initial_state(self) -> np.ndarray:
        """A fresh float64 state vector (its first field ``started`` = 0 means "not started")."""
        return np.zeros(self.state_layout.size(self.dims()))

    def param_fields(self) -> Any:
        """:meth:`params` as a NamedTuple of named fields."""
        return self.param_layout.unpack(self.params(), self.dims())

    def state_fields(self, state: np.ndarray | None = None) -> Any:
        """Named views of ``state`` (default: the state after the last :meth:`step`)."""
        st = self._state if state is None else state
        if st is None:
            st = self.initial_state()
        return self.state_layout.unpack(st, self.dims())

    def gains(self) -> dict[str, Any]:
        """The gains as a name -> value map (written to scenario files and JSON)."""
        return {}

    @property
    def design_note(self) -> str:
        """What the controller's design decided that a user should know ("" when nothing).

        The pre-flight check reports it as a warning (``risefly check``, and the report's Warnings).
        """
        return ""

    @property
    def n_learned(self) -> int:
        """Number of parameters the controller estimates online (0 for fixed-gain laws)."""
        return 0

    @classmethod
    def from_spec(cls, spec: dict[str, Any], plant: Any) -> Controller:
        """Build from a scenario's ``[controller]`` table for ``plant``.

        The only plant knowledge a robust-family controller receives is D, the signs of the SDU
        decomposition of CB (3.6), unless the table gives ``D``; subclasses that are allowed more
        (the known C, structure; an oracle's A, B) add it here.
        """
        spec = dict(spec)
        params = inspect.signature(cls.__init__).parameters
        if "D" in params and "D" not in spec:
            spec["D"] = sdu_decomposition(plant.omega, plant.outputs, plant.inputs).D
        unknown = [k for k in spec if k not in params or k == "self"]
        if unknown:
            known = ", ".join(p for p in params if p != "self")
            raise InputError(f"controller {cls.name}: unknown parameter(s) {', '.join(unknown)}; known: {known}")
        missing = [
            p for p, v in params.items() if p != "self" and v.default is inspect.Parameter.empty and p not in spec
        ]
        if missing:
            raise InputError(
                f"controller {cls.name}: missing gain(s) {', '.join(missing)}; give them under [controller]"
            )
        return cls(**spec)

    # -- stepping from Python -------------------------------------------------------------------
    def reset(self, dt: float) -> None:
        """Start a new run with sample time ``dt`` [s]."""
        self._dt = positive_scalar(dt, "dt")
        self._state = self.initial_state()
        self._params = self.params()

    @property
    def state(self) -> np.ndarray | None:
        """A copy of the internal state after the last :meth:`step` (None before :meth:`reset`).

        The same layout as a compiled run's ``record.meta["controller_state"]``.
        """
        return None if self._state is None else self._state.copy()

    def step(
        self,
        t: float,
        y: np.ndarray,
        y_m: np.ndarray,
        *,
        x_m: np.ndarray | None = None,
        x_m_dot: np.ndarray | None = None,
        x_m_ddot: np.ndarray | None = None,
        x: np.ndarray | None = None,
        dt: float | None = None,
    ) -> np.ndarray:
        """Compute u at time ``t`` from the measured output ``y`` and the reference output ``y_m``.

        Parameters
        ----------
        t : float
            Time of the sample [s].
        y, y_m : ndarray, shape (m,)
        x_m, x_m_dot, x_m_ddot : ndarray, optional
            Reference-model state and its first two derivatives (only controllers whose ``reads``
            contains ``"x_m"`` need them).
        x : ndarray, optional
            Plant state (only oracle baselines read it).
        dt : float, optional
            Time since the previous sample, if it differs from the ``dt`` given to :meth:`reset`.

        Returns
        -------
        ndarray, shape (m,)
            The control input to hold until the next sample (a new array).
        """
        if self._state is None:
            raise InputError("call reset(dt) before step()")
        y = as_vector(y, "y", self.m)
        y_m = as_vector(y_m, "y_m", self.m)
        parts = (x_m, x_m_dot, x_m_ddot)
        if all(p is not None for p in parts):
            ref = np.concatenate([np.asarray(p, dtype=float).ravel() for p in parts])
        elif "x_m" in self.reads:
            raise InputError(f"controller {self.name} needs x_m, x_m_dot and x_m_ddot at every step")
        else:
            ref = np.empty(0)
        if x is None and "x" in self.reads:
            raise InputError(f"controller {self.name} needs the plant state x (it is an oracle baseline)")
        xv = np.empty(0) if x is None else np.asarray(x, dtype=float)
        step_dt = self._dt if dt is None else float(dt)
        step_once(kind_tag(self.kind), self._params, self._state, float(t), step_dt, y - y_m, y, y_m, ref, xv, self._u)
        return self._u.copy()
