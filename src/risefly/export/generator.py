"""Generate the C99 header and source of one controller.

The step's C comes from the controller's kernel (:mod:`risefly.export.translate`), the structs
from its declared layouts (:mod:`risefly.export.layout`). The templates
(``templates/controller.{h,c}.j2``) hold the hand-written frame around it (``init``, ``reset``,
the step's wrapper, ``limit``); this module fills in names, sizes, the ``const`` parameter
initializer, the validations of ``init`` and the operation counts stated in the header. Jinja2
renders with autoescape off (the output is C, not HTML); every user string goes through
:func:`comment_text` and every identifier through :func:`risefly.export.translate.c_identifier`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import jinja2
import numpy as np

from risefly.controllers.base import Controller
from risefly.errors import InputError
from risefly.export.layout import CField, CLayout, layout_of
from risefly.export.translate import Cost, Translation, translate

__all__ = ["PRECISIONS", "ExportedController", "generate"]

PRECISIONS = ("double", "float")
_TEMPLATES = Path(__file__).with_name("templates")


@dataclass(frozen=True)
class ExportedController:
    """The generated files of one controller.

    Attributes
    ----------
    name : str
        risefly controller name.
    base : str
        File stem (``risefly_<name>``); the files are ``base + ".h"`` and ``base + ".c"``.
    prefix : str
        C identifier prefix (``rf_<name>``).
    header, source : str
        File contents.
    layout : CLayout
    precision : str
    state_bytes, params_bytes : int
        sizeof the state and parameter structs on a target with 4-byte int and naturally
        aligned reals (x86-64, Cortex-M; checked against the host compiler in the tests).
    """

    name: str
    base: str
    prefix: str
    header: str
    source: str
    layout: CLayout
    precision: str
    state_bytes: int
    params_bytes: int

    def write(self, directory: str | Path) -> list[Path]:
        """Write the header and source into ``directory`` (created); returns the two paths."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        paths = [out / f"{self.base}.h", out / f"{self.base}.c"]
        paths[0].write_text(self.header)
        paths[1].write_text(self.source)
        return paths


def comment_text(text: str) -> str:
    """``text`` made safe inside a C block comment: printable ASCII only, and no ``*/`` or ``/*``.

    A scenario's name is the one user string the generated C carries (in comments); without this
    a name holding ``*/`` would end the comment and put its rest into the compiled code.
    """
    safe = "".join(c if " " <= c <= "~" else "?" for c in str(text))
    while "*/" in safe or "/*" in safe:
        safe = safe.replace("*/", "* /").replace("/*", "/ *")
    return safe


def _literal(value: float, precision: str) -> str:
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    if math.isnan(value):
        raise InputError("a controller parameter is NaN; it cannot be exported")
    text = repr(float(value))
    return text + "f" if precision == "float" else text


def _size_text(size: str | None, up: str) -> str | None:
    if size is None:
        return None
    return re.sub(r"[A-Za-z_][A-Za-z0-9_]*", lambda mt: f"{up}_{mt.group(0)}", size)


class _Member:
    """A CField as the templates see it."""

    def __init__(self, f: CField, up: str, precision: str) -> None:
        self.name, self.comment, self.length = f.name, comment_text(f.comment), f.size
        self.length_text = _size_text(f.size, up)
        self.integer = f.integer
        if f.integer:
            vals = [str(int(v)) for v in np.asarray(f.values).ravel()]
        else:
            vals = [_literal(float(v), precision) for v in np.asarray(f.values).ravel()]
        if f.size is None:
            self.initializer = vals[0]
        else:
            lines = [", ".join(vals[i : i + 6]) for i in range(0, len(vals), 6)]
            self.initializer = "{" + ", \\\n        ".join(lines) + "}"

    def ctype_of(self, prefix: str) -> str:
        return "int" if self.integer else f"{prefix}_real"


def _struct_bytes(fields: list[CField], real_size: int) -> int:
    off, align = 0, 1
    for f in fields:
        size, al = (4, 4) if f.integer else (real_size, real_size)
        off = -(-off // al) * al + size * f.count
        align = max(align, al)
    return -(-off // align) * align


def _cost_text(cost: Cost, lay: CLayout, up: str) -> str:
    """The step's cost as the header states it: a bound, its formula, divisions and libm calls."""
    env = {f"{up}_{k}": v for k, (v, _) in lay.sizes.items()}
    short = {f"{up}_{k}": k for k in lay.sizes}
    text = f"at most {cost.flops.value(env)} floating-point operations ({cost.flops.text(short)})"
    if cost.divisions.terms:
        text += f", {cost.divisions.value(env)} of them divisions"
    for fn, n in sorted(cost.calls.items()):
        text += f", {n.value(env)} {fn} call{'s' if n.value(env) != 1 else ''} ({n.text(short)})"
    return text


def _costs(lay: CLayout, tr: Translation, precision: str, up: str) -> dict[str, str]:
    """Upper bounds of the operations per call: the step's counted from the kernel's AST.

    Floating-point adds, subtracts, multiplies, divides, negations, compares and int-to-real
    conversions each count one, times the trip counts of the loops around them (a branch counts
    its costlier side); float builds add 4 per compensated (Kahan) update.
    """
    m = lay.sizes["M"][0]
    step = _cost_text(tr.cost, lay, up) + f", plus M = {m} subtractions for e = y - y_m"
    init = f"at most {sum(f.count for f in lay.params) + 1} comparisons, then reset"
    reset = "one store per state member"
    if lay.anti_windup:
        limit = f"at most {9 * m} floating-point operations"
    else:
        limit = f"{3 * m} floating-point operations (plain clipping: this law declares no int_e and Pi to restore)"
    return {"step": step, "init": init, "reset": reset, "limit": limit}


def generate(
    controller: Controller, dt: float, precision: str = "double", scenario: str = "scenario"
) -> ExportedController:
    """Generate the C files of ``controller`` for sample time ``dt``.

    The step's C is translated from the controller's kernel (:mod:`risefly.export.translate`);
    the structs come from its declared layouts (:func:`risefly.export.layout.layout_of`).

    Parameters
    ----------
    controller : Controller
        A shipped exportable controller (:data:`risefly.export.layout.LAYOUTS`) or a law of one's own.
    dt : float
        Sample time [s], stored in the parameter struct.
    precision : {"double", "float"}
        The real type of every struct member and of the arithmetic.
    scenario : str
        Name written into the header comment.

    Returns
    -------
    ExportedController
    """
    if precision not in PRECISIONS:
        raise InputError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if not (dt > 0 and math.isfinite(dt)):
        raise InputError(f"dt must be a positive number of seconds, got {dt!r}")
    lay0 = layout_of(controller)
    name = lay0.kind
    prefix, base, up = f"rf_{name}", f"risefly_{name}", f"RF_{name.upper()}"
    macros = {d: f"{up}_{short}" for d, short in lay0.dims.items()}
    dims = {d: lay0.sizes[short][0] for d, short in lay0.dims.items()}
    tr = translate(
        controller.kernel,
        prefix,
        precision,
        controller.param_layout,
        controller.state_layout,
        dims,
        macros,
        lay0.reads_ref,
    )
    lay = layout_of(controller, tr.int_fields)
    params_fields = [*lay.params, CField("dt", np.array([float(dt)]), "sample time [s]")]
    members = [_Member(f, up, precision) for f in params_fields]
    state = [_Member(f, up, precision) for f in lay.state]
    # float builds carry the compensation terms of the running sums, after the mirrored fields
    comp_fields: list[CField] = []
    if precision == "float":
        for f in lay.state:
            if f.name in lay.integral:
                comp_fields.append(CField(f"c_{f.name}", np.zeros(f.count), f"compensation of {f.name}", f.size))
    if lay.anti_windup:  # int e and Pi (and their compensation) from before the sample, for _limit
        for fname in ("int_e", "Pi") + (("c_int_e", "c_Pi") if precision == "float" else ()):
            if fname.startswith("c_") and fname[2:] not in lay.integral:
                continue
            comp_fields.append(
                CField(f"saved_{fname}", np.zeros(lay.sizes["M"][0]), f"{fname} before this sample", "M")
            )
    compensation = [_Member(f, up, precision) for f in comp_fields]
    saved = [f.name[len("saved_") :] for f in comp_fields if f.name.startswith("saved_")]
    index = {f.name: i + 1 for i, f in enumerate(params_fields)}
    checks = []
    for fname, cond in lay.checks:
        f = next(x for x in params_fields if x.name == fname)
        if f.size is None:
            checks.append((index[fname], None, cond or f"p->{fname} > RF_L(0.0)"))
        else:
            checks.append((index[fname], _size_text(f.size, up), cond))
    real_size = 8 if precision == "double" else 4
    call_args = {"dt": "p->dt", "e": "e", "y": "y", "ym": "y_m", "ref": "ref", "u": "u"}
    args = ["p", "s"] + [call_args[a] for a in tr.entry_args if a not in ("params", "state")]
    ctx = {
        "P": base,
        "P_UP": up,
        "p": prefix,
        "kind": name,
        "title": comment_text(f"risefly {lay.title}"),
        "equations": lay.equations,
        "kernel": comment_text(lay.kernel),
        "translated": ", ".join(comment_text(q) for q in tr.functions_list[:-1]) or "none",
        "scenario": comment_text(scenario),
        "precision": precision,
        "ctype": precision,
        "dt_text": f"{dt:g}",
        "reads_ref": lay.reads_ref,
        "anti_windup": lay.anti_windup,
        "defines": [(k, v, comment_text(c)) for k, (v, c) in lay.sizes.items()],
        "params": members,
        "state": state,
        "compensation": compensation,
        "saved": saved,
        "kahan": precision == "float" and bool(lay.integral),
        "helpers": tr.helpers,
        "functions": tr.functions,
        "entry_call": f"{tr.entry}({', '.join(args)})",
        "uses_ref": "ref" in args,
        "checks": checks,
        "any_loop_check": any(c[1] is not None for c in checks),
        "dt_index": index["dt"],
        "cost": _costs(lay, tr, precision, up),
        "state_bytes": _struct_bytes(lay.state + comp_fields, real_size),
        "params_bytes": _struct_bytes(params_fields, real_size),
    }
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(_TEMPLATES)),
        autoescape=False,
        keep_trailing_newline=True,
        undefined=jinja2.StrictUndefined,
    )
    header = env.get_template("controller.h.j2").render(ctx)
    source = env.get_template("controller.c.j2").render(ctx)
    return ExportedController(
        name, base, prefix, header, source, lay, precision, ctx["state_bytes"], ctx["params_bytes"]
    )
