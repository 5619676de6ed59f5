"""The C structs of a controller, derived from its declared layouts; and what is not derivable.

Every field of the controller's ``param_layout`` and ``state_layout`` becomes a struct member of
the same name, in order (:func:`layout_of`): the state struct read back as an array *is* the
kernel's state vector, element for element, and the parameter struct holds the parameter vector's
fields except the dimension fields (``npairs``, ``nb``), which become ``#define`` sizes like the
layouts' other dimensions (``M``, ``N``). A parameter field the kernel reads only as an integer
(``int(rows[b])``, found by :mod:`risefly.export.translate`) is an ``int`` member.

What the kernels do not say, and so stays here, per controller: the validations of ``init``
(:data:`CHECKS`, the constructors' checks of the gains) and which shipped laws are exported at all
(:data:`LAYOUTS`; :data:`NOT_EXPORTED` says why the others are not). A law defined outside risefly
exports whenever its kernel translates; its ``init`` checks only ``dt``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from risefly.controllers import (
    MacKunis2009Controller,
    NeuralRobustController,
    PIDController,
    RobustAdaptiveController,
    RobustController,
    RobustOptimalController,
)
from risefly.controllers.base import Controller
from risefly.errors import InputError
from risefly.export.translate import c_identifier

__all__ = ["CHECKS", "LAYOUTS", "NOT_EXPORTED", "CField", "CLayout", "exportable", "layout_of"]


@dataclass(frozen=True)
class CField:
    """One struct member.

    Parameters
    ----------
    name : str
        C identifier.
    values : ndarray
        Its values (parameters only; zeros for state fields).
    comment : str
        What it is, with the thesis equation (the layout field's ``doc``).
    size : str or None
        Length as a C expression of the size macros' short names ("M", "NB * (M + NPAIRS)");
        None for a scalar.
    integer : bool
        An ``int`` member (indices) instead of a real.
    """

    name: str
    values: np.ndarray
    comment: str
    size: str | None = None
    integer: bool = False

    @property
    def count(self) -> int:
        """Number of scalars in the member."""
        return int(np.asarray(self.values).size)


@dataclass
class CLayout:
    """Everything the templates need to know about one controller.

    ``sizes`` are the ``#define`` sizes (short name -> (value, comment)): M always, N where the
    law reads the reference signals, and every other dimension of the layouts; ``params``/``state``
    the struct members in order, ``checks`` the validations of ``init`` as (field name, C condition
    on element ``i``, or None for a scalar's default ``> 0``).
    """

    kind: str
    title: str
    equations: str
    kernel: str
    sizes: dict[str, tuple[int, str]]
    params: list[CField]
    state: list[CField]
    checks: list[tuple[str, str | None]] = field(default_factory=list)
    reads_ref: bool = False
    anti_windup: bool = False
    integral: tuple[str, ...] = ()  #: state fields kept as compensated sums in float builds
    dims: dict[str, str] = field(default_factory=dict)  #: dimension name -> short macro name


_SIGN = "p->{f}[i] == RF_L(1.0) || p->{f}[i] == RF_L(-1.0)"
_POS = "p->{f}[i] > RF_L(0.0)"


def _checks(*spec: tuple[str, str | None]) -> list[tuple[str, str | None]]:
    return [(f, None if c is None else c.format(f=f)) for f, c in spec]


_FAMILY = [("D", _SIGN), ("K", _POS), ("Lambda", _POS), ("beta", _POS)]
_LEARNING = [("Gamma", _POS), ("bound", _POS)]

#: The validations of ``init``, per shipped law: what its constructor checks of the gains.
CHECKS: dict[str, list[tuple[str, str | None]]] = {
    "robust": _checks(*_FAMILY),
    "robust_optimal": _checks(*_FAMILY),
    "robust_adaptive": _checks(*_FAMILY, *_LEARNING),
    "nn_robust": _checks(*_FAMILY, *_LEARNING),
    "mackunis2009": _checks(("alpha", _POS), ("beta", _POS), *_LEARNING),
    "pid": _checks(("tau_d", None), ("D", _SIGN), ("Kp", _POS), ("i_max", _POS), ("u_max", _POS)),
}

#: The shipped laws that are exported, by name (exact types: a subclass with its own kernel, e.g.
#: the self-tuning law, is not its parent).
LAYOUTS: dict[str, type[Controller]] = {
    "robust": RobustController,
    "robust_optimal": RobustOptimalController,
    "robust_adaptive": RobustAdaptiveController,
    "nn_robust": NeuralRobustController,
    "mackunis2009": MacKunis2009Controller,
    "pid": PIDController,
}

#: Shipped laws that are not exported, and why.
NOT_EXPORTED = {
    "lqr": "it reads the plant state x and is designed from the true model: an oracle baseline, not a flight law",
    "robust_selftuning": "a tuning law: freeze its gains (risefly tune) and export robust with them",
}

_COMMENTS = {"m": "outputs = inputs", "n": "reference-model states"}


def exportable(controller: Controller) -> str | None:
    """None if ``controller`` may be exported, else the one-line reason it may not."""
    name = controller.name
    module = type(controller).__module__
    own = module == "risefly" or module.startswith("risefly.")
    known = ", ".join(LAYOUTS)
    if name in NOT_EXPORTED and own:
        return f"controller {name!r} cannot be exported to C: {NOT_EXPORTED[name]}; exportable: {known}"
    if own and (name not in LAYOUTS or type(controller) is not LAYOUTS[name]):
        return f"controller {name!r} cannot be exported to C; exportable controllers: {known}"
    if controller.reads & {"x"}:
        return f"controller {name!r} cannot be exported to C: it reads the plant state x, which the C step has not"
    return None


def _size_c(size: str, short: dict[str, str]) -> str:
    """A layout size expression ("nb*(m+npairs)") in the short macro names ("NB * (M + NPAIRS)")."""
    text = re.sub(r"[A-Za-z_][A-Za-z0-9_]*", lambda mt: short[mt.group(0)], size.replace(" ", ""))
    return re.sub(r"\s*([+\-*])\s*", r" \1 ", text).replace("/ /", "//")


def layout_of(controller: Controller, integer_fields: frozenset[str] = frozenset()) -> CLayout:
    """The C layout of ``controller``; raises InputError for a controller the exporter cannot emit."""
    why = exportable(controller)
    if why is not None:
        raise InputError(why)
    name = controller.name
    plan, slan = controller.param_layout, controller.state_layout
    dims = {k: int(v) for k, v in controller.dims().items()}
    reads_ref = bool(controller.reads & {"x_m"})
    if reads_ref and "n" not in dims:
        raise InputError(f"controller {name!r} reads the reference signals but its dims() gives no n")
    where = f"controller {name}: "
    for f in (*plan.fields, *slan.fields):
        c_identifier(f.name, where + "field ")
    names = [*dict.fromkeys([*plan.dims, *slan.dims, *(f.name for f in plan.fields if f.dim)])]
    if reads_ref and "n" not in names:
        names.append("n")
    if "m" not in names:
        names.insert(0, "m")
    short: dict[str, str] = {}
    docs = {f.name: f.doc for f in plan.fields if f.dim}
    sizes: dict[str, tuple[int, str]] = {}
    for d in ["m", *[x for x in names if x != "m"]]:
        up = c_identifier(d, where + "dimension ").upper()
        if up in sizes or d not in dims:
            raise InputError(f"{where}dimension {d!r} is {'repeated' if up in sizes else 'not in its dims()'}")
        short[d] = up
        sizes[up] = (dims[d], _COMMENTS.get(d, docs.get(d, f"the dimension {d}")))
    declared = plan.unpack(controller.params(), dims)._asdict()
    params = []
    for f in plan.fields:
        if f.dim:
            continue
        values = np.asarray(declared[f.name], dtype=float).ravel()
        integer = f.name in integer_fields and bool(np.all(values == np.round(values)))
        size = None if f.size == "1" else _size_c(f.size, short)
        params.append(CField(f.name, values.astype(np.int64) if integer else values, f.doc, size, integer))
    state_sizes = slan.sizes(dims)
    state = [
        CField(f.name, np.zeros(state_sizes[f.name]), f.doc, None if f.size == "1" else _size_c(f.size, short))
        for f in slan.fields
    ]
    expected = controller.initial_state().size
    got = sum(f.count for f in state)
    if got != expected:  # the state struct must be the state vector, element for element
        raise AssertionError(f"{name}: C state has {got} reals, the kernel's state {expected}")
    pnames, snames = {f.name for f in plan.fields}, {f.name for f in slan.fields}
    for f in slan.fields:
        for extra in (f"c_{f.name}", f"saved_{f.name}", f"saved_c_{f.name}"):
            if extra in snames:
                raise InputError(f"{where}state field {extra!r} clashes with a name the C export adds")
    if "dt" in pnames:
        raise InputError(f"{where}parameter field 'dt' clashes with the sample time the C export adds")
    doc = (type(controller).__doc__ or name).strip().splitlines()[0].rstrip(".")
    fn = getattr(controller.kernel, "py_func", controller.kernel)
    return CLayout(
        name,
        doc,
        "",
        f"{fn.__module__}.{fn.__qualname__}",
        sizes,
        params,
        state,
        list(CHECKS.get(name, [])) if name in LAYOUTS else [],
        reads_ref=reads_ref,
        anti_windup="D" in pnames and {"int_e", "Pi"} <= snames,
        integral=tuple(f.name for f in slan.fields if f.integral),
        dims=short,
    )
