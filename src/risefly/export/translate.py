"""Translate a controller's numba kernel into C99: the body of ``rf_<name>_step`` and its helpers.

The control law has one definition, its ``@kernel`` function (``robust_step``, ``pid_step``, a
user's own). :func:`translate` reads that function's source (``inspect.getsource`` of its
``py_func``), parses it with :mod:`ast`, checks that it stays inside the *kernel subset* and emits
one ``static`` C function per kernel and per ``@kernel`` helper it calls (``sign_of``,
``tanh_fast``, ``learning_feedforward``), statement for statement, in the kernel's order of
operations (so a double build agrees with the kernel to rounding).

The kernel subset
-----------------
The subset of :mod:`risefly.controllers.kernel_source` (:func:`~risefly.controllers.kernel_source.check_subset`
runs first, so the batched lanes and the C accept the same kernels), and within it what C needs:

- assignments to scalar locals, ``+= -= *= /=``, tuple assignments of as many values;
- ``for`` over ``range(a[, b[, step]])`` with sizes or integers, and over a module-level tuple
  of constants (unrolled, ``for bit, factor in TABLE`` too); ``if``/``elif``/``else``;
  ``return`` of one scalar (helpers) or of nothing;
- arithmetic ``+ - * / **``, ``//`` and ``%`` of sizes, comparisons (one operator), ``and``,
  ``or``, ``not``, ``x if c else y``; ``min``/``max`` of two values, ``abs``, ``int``,
  ``float``, ``.shape[0]``; the ``math``/NumPy scalar functions of :data:`LIBM`;
- integer and float constants of the kernel or of its module's globals;
- fields read through the layout's offsets: ``P = robust_params_at(params, m)``,
  ``params[P.K + i]``, ``state[S.started]``, and views of fields ``G = state[S.G : S.G + p]``;
- calls of other ``@kernel`` functions (each becomes a ``static`` C function, specialised for
  the sizes it is called with).

Two Python facts the C does not keep, so a kernel must not rely on them: after ``for i in range(n)``
Python leaves ``i = n - 1`` where C leaves ``n``; and a negative index counts from the end in Python
(a negative constant index is refused, a run-time one is not checked, as numba does not check it).

Anything else (``while``, a list, a string, a NumPy array constructor, a call of a Python
function, an attribute of something other than a layout's offsets, ...) is refused with one line
naming the construct and its source line (:class:`risefly.errors.InputError`). Identifiers pass
into the C only if they match ``[A-Za-z_][A-Za-z0-9_]*`` and are no C keyword or name the
generated C uses itself; no kernel comment or string reaches the C.

Sizes (``m = e.shape[0]``, ``n = ref.shape[0] // 3``, ``P.nb``, ``q = m + P.npairs``) are
compile-time: each becomes an expression of the ``#define`` sizes, so loops run over constants
and the operation counts of the header are polynomials in them (:class:`Poly`): each floating-point
add, subtract, multiply, divide, negation, compare and int-to-real conversion counts one, times the
trip counts of the loops around it; a branch counts its costlier side; libm calls are counted apart.

Float builds keep the running sums as compensated (Kahan) sums: a state field declared
``Field(..., integral=True)`` whose element is updated as ``x = x_old + increment`` (directly, by
``+=``, through a local that holds the old value, or as ``g = G[k] + inc`` followed by
``G[k] = g``) gets ``rf_kadd(&x, &c_x, increment)``; any other store to it also clears its
compensation term.

Hand-written C that remains (the translator does not express these):

- ``rf_<name>_init``: the parameter checks (the Python constructors' validation, not part of the
  kernel: listed per controller in :mod:`risefly.export.layout`), then ``reset``;
- ``rf_<name>_reset``: clears the state struct (one loop over its reals);
- ``rf_<name>_step``'s wrapper: ``e = y - y_m`` (the engine forms e before it calls a kernel),
  the anti-windup's copy of ``int_e``/``Pi`` from before the sample, and the call of the
  translated kernel with ``p->dt``;
- ``rf_<name>_limit``: the actuator clip, with the conditional-integration anti-windup of the
  laws that declare ``D``, ``int_e`` and ``Pi`` (the engine's ``fdm.sample.flight_sample``, not a
  kernel);
- ``rf_kadd``, ``rf_min``/``rf_max``, ``rf_clip``: three-line static helpers the translated code
  calls (the compensated sum has no Python counterpart: the kernels run in float64).
"""

from __future__ import annotations

import ast
import inspect
import math
import os
import re
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from risefly.controllers.kernel_source import check_subset, kernel_source
from risefly.controllers.layout import Layout
from risefly.errors import InputError

__all__ = ["LIBM", "Poly", "Translation", "c_identifier", "translate"]

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
    "_Bool _Complex _Imaginary".split()
)
#: Names the generated C uses itself (besides the rf_/RF_ prefixes and libm's functions).
_MATH_H = frozenset(
    "acos asin atan atan2 cos sin tan cosh sinh tanh acosh asinh atanh exp exp2 expm1 frexp ilogb ldexp log log10 "
    "log1p log2 logb modf scalbn scalbln cbrt fabs hypot pow sqrt erf erfc lgamma tgamma ceil floor nearbyint rint "
    "lrint llrint round lround llround trunc fmod remainder remquo copysign nan nextafter nexttoward fdim fmax fmin "
    "fma isnan isinf isfinite isnormal signbit fpclassify isgreater isgreaterequal isless islessequal islessgreater "
    "isunordered math_errhandling".split()
)
_RESERVED = frozenset({"real", "INFINITY", "NAN", "errno", "main", "NULL", "offsetof", "size_t", "assert"}) | C_KEYWORDS

#: NumPy/math scalar functions the subset allows: Python name -> (C double name, argument count).
LIBM: dict[str, tuple[str, int]] = {
    "tanh": ("tanh", 1),
    "floor": ("floor", 1),
    "ceil": ("ceil", 1),
    "sqrt": ("sqrt", 1),
    "exp": ("exp", 1),
    "log": ("log", 1),
    "sin": ("sin", 1),
    "cos": ("cos", 1),
    "tan": ("tan", 1),
    "atan": ("atan", 1),
    "arctan": ("atan", 1),
    "atan2": ("atan2", 2),
    "arctan2": ("atan2", 2),
    "fabs": ("fabs", 1),
    "abs": ("fabs", 1),
    "absolute": ("fabs", 1),
}
_LIBM_NAMES = frozenset(c for c, _ in LIBM.values()) | frozenset(c + "f" for c, _ in LIBM.values()) | {"pow", "powf"}


def c_identifier(name: str, where: str = "") -> str:
    """``name`` if it may appear in the generated C as an identifier; else InputError (one line)."""
    if (
        not isinstance(name, str)
        or not _IDENT.fullmatch(name)
        or name in _RESERVED
        or name in _LIBM_NAMES
        or name in _MATH_H
        or (name.endswith(("f", "l")) and name[:-1] in _MATH_H)
        or name.startswith(("FP_", "HUGE_VAL", "MATH_ERR"))
        or name.lower().startswith("rf_")
        or name.startswith("__")
        or (name.startswith("_") and len(name) > 1 and name[1].isupper())
    ):
        shown = ascii(name)
        raise InputError(
            f"{where}identifier {shown} cannot be a C name (ASCII [A-Za-z_][A-Za-z0-9_]*, no C keyword, "
            "no rf_ prefix, none of the names the generated C uses); rename it"
        )
    return name


# -- symbolic sizes -----------------------------------------------------------------------------


class Poly:
    """An integer polynomial in the size macros (``{("M",): 21, (): 2}`` is 21 M + 2)."""

    __slots__ = ("terms",)

    def __init__(self, terms: dict[tuple[str, ...], int] | None = None) -> None:
        self.terms = {k: v for k, v in (terms or {}).items() if v != 0}

    @staticmethod
    def const(c: int) -> Poly:
        """The constant ``c``."""
        return Poly({(): int(c)})

    @staticmethod
    def sym(name: str) -> Poly:
        """The size macro ``name``."""
        return Poly({(name,): 1})

    def __add__(self, other: Poly) -> Poly:
        out = dict(self.terms)
        for k, v in other.terms.items():
            out[k] = out.get(k, 0) + v
        return Poly(out)

    def __sub__(self, other: Poly) -> Poly:
        return self + other.scale(-1)

    def scale(self, c: int) -> Poly:
        """Every coefficient times ``c``."""
        return Poly({k: v * c for k, v in self.terms.items()})

    def __mul__(self, other: Poly) -> Poly:
        out: dict[tuple[str, ...], int] = {}
        for k1, v1 in self.terms.items():
            for k2, v2 in other.terms.items():
                k = tuple(sorted(k1 + k2))
                out[k] = out.get(k, 0) + v1 * v2
        return Poly(out)

    def floordiv(self, c: int) -> Poly | None:
        """Exact division by a positive integer constant, or None."""
        if c <= 0 or any(v % c for v in self.terms.values()):
            return None
        return Poly({k: v // c for k, v in self.terms.items()})

    def maximum(self, other: Poly) -> Poly:
        """Coefficient-wise maximum: an upper bound of both for non-negative sizes."""
        keys = set(self.terms) | set(other.terms)
        return Poly({k: max(self.terms.get(k, 0), other.terms.get(k, 0)) for k in keys})

    def is_const(self) -> bool:
        """No size macro in it."""
        return all(k == () for k in self.terms)

    def value(self, env: dict[str, int]) -> int:
        """Its value for the sizes ``env``."""
        return sum(v * math.prod(env[s] for s in k) for k, v in self.terms.items())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Poly) and self.terms == other.terms

    def __hash__(self) -> int:
        return hash(tuple(sorted(self.terms.items())))

    def _ordered(self) -> list[tuple[tuple[str, ...], int]]:
        return sorted(self.terms.items(), key=lambda kv: (-len(kv[0]), kv[0]))

    def text(self, short: dict[str, str] | None = None) -> str:
        """Human form: ``21 M + 2 M NPAIRS + 4``."""
        if not self.terms:
            return "0"
        parts = []
        for k, v in self._ordered():
            names = " ".join((short or {}).get(s, s) for s in k)
            body = names if v == 1 and names else (f"{v} {names}".strip())
            parts.append((v < 0, body.lstrip("-")))
        out = ("- " if parts[0][0] else "") + parts[0][1]
        for neg, body in parts[1:]:
            out += (" - " if neg else " + ") + body
        return out

    def c(self) -> str:
        """C integer expression of the macros."""
        if not self.terms:
            return "0"
        parts = []
        for k, v in self._ordered():
            factors = ([] if abs(v) == 1 and k else [str(abs(v))]) + list(k)
            parts.append((v < 0, " * ".join(factors)))
        out = ("-" if parts[0][0] else "") + parts[0][1]
        for neg, body in parts[1:]:
            out += (" - " if neg else " + ") + body
        return out


@dataclass
class Cost:
    """Operations of a piece of code: floating-point operations, divisions, libm calls."""

    flops: Poly = field(default_factory=Poly)
    divisions: Poly = field(default_factory=Poly)
    calls: dict[str, Poly] = field(default_factory=dict)

    def __add__(self, other: Cost) -> Cost:
        calls = dict(self.calls)
        for k, v in other.calls.items():
            calls[k] = calls.get(k, Poly()) + v
        return Cost(self.flops + other.flops, self.divisions + other.divisions, calls)

    def times(self, n: Poly) -> Cost:
        """The cost of ``n`` runs (a loop's trip count)."""
        return Cost(self.flops * n, self.divisions * n, {k: v * n for k, v in self.calls.items()})

    def maximum(self, other: Cost) -> Cost:
        """The costlier of two branches, coefficient by coefficient."""
        keys = set(self.calls) | set(other.calls)
        calls = {k: self.calls.get(k, Poly()).maximum(other.calls.get(k, Poly())) for k in keys}
        return Cost(self.flops.maximum(other.flops), self.divisions.maximum(other.divisions), calls)


def _flop(n: int = 1) -> Cost:
    return Cost(Poly.const(n))


# -- values the translator tracks ------------------------------------------------------------------

REAL, INT, BOOL = "real", "int", "bool"
_PREC = {"?:": 3, "||": 4, "&&": 5, "==": 9, "!=": 9, "<": 10, "<=": 10, ">": 10, ">=": 10}
_PREC.update({"+": 12, "-": 12, "*": 13, "/": 13, "%": 13})
UNARY, PRIMARY = 15, 16


@dataclass
class Expr:
    """A C scalar expression: text, type, precedence of its top operator, its cost."""

    c: str
    ty: str
    prec: int = PRIMARY
    cost: Cost = field(default_factory=Cost)


@dataclass(frozen=True)
class Size:
    """A compile-time size (an expression of the #define sizes)."""

    poly: Poly


@dataclass(frozen=True)
class Vec:
    """The parameter or state struct (``which``), known in C as ``name`` (a pointer)."""

    which: str  # "params" or "state"
    name: str


@dataclass(frozen=True)
class Offsets:
    """What a layout's index function returned: where the fields of ``layout`` start in ``vec``."""

    layout: Layout
    which: str


@dataclass(frozen=True)
class FieldRef:
    """``P.K``: the start of field ``name`` in the ``which`` vector."""

    which: str
    name: str


@dataclass(frozen=True)
class Array:
    """A pointer to reals: an argument (``e``, ``u``, a helper's array parameter) or a field view.

    ``base`` is the C pointer expression; for a field view ``field`` names the field and
    ``offset`` is the view's start inside it (C text, "" for 0).
    """

    base: str
    const: bool
    length: Poly | None
    which: str | None = None
    field: str | None = None
    offset: str = ""
    param: str | None = None  # the helper parameter it is (for the writes record)
    fieldptr: str | None = None  # ``state->G``: the field's own pointer, for element access


@dataclass(frozen=True)
class ConstTuple:
    """A module-level tuple of constants (loops over it are unrolled)."""

    values: tuple


@dataclass(frozen=True)
class Func:
    """A ``@kernel`` helper."""

    dispatcher: Any


@dataclass(frozen=True)
class Module:
    """The ``math`` or ``numpy`` module."""

    name: str


@dataclass(frozen=True)
class Builtin:
    name: str


# -- the translation of one file ------------------------------------------------------------------


@dataclass
class Translation:
    """The translated C of one controller."""

    functions: str  #: the static C functions, callees first
    entry: str  #: C name of the kernel's function
    entry_args: tuple[str, ...]  #: which of (dt, e, y, ym, ref, u) it takes, in order
    cost: Cost  #: of one call of the kernel
    int_fields: frozenset[str]  #: parameter fields read only as integers (C ``int`` members)
    reads_ref: bool
    helpers: frozenset[str]  #: rf_min, rf_max, rf_kadd, rf_imin, rf_imax where used
    functions_list: tuple[str, ...]  #: Python qualified names translated, in order


@dataclass
class _FileContext:
    prefix: str
    precision: str
    params_layout: Layout
    state_layout: Layout
    sizes: dict[str, str]  #: dimension name -> macro
    dims: dict[str, int]  #: dimension name -> value
    integral: frozenset[str]
    emitted: list[tuple[str, str]] = field(default_factory=list)  # (C name, code)
    specs: dict[tuple, tuple[str, Any]] = field(default_factory=dict)
    helpers: set[str] = field(default_factory=set)
    int_reads: dict[str, bool] = field(default_factory=dict)  # param field -> only int reads so far
    reads_ref: bool = False
    names: set[str] = field(default_factory=set)
    order: list[str] = field(default_factory=list)
    stack: list[Any] = field(default_factory=list)  #: functions being translated (no recursion)

    def macro_env(self) -> dict[str, int]:
        return {self.sizes[k]: v for k, v in self.dims.items() if k in self.sizes}


def _where(fn: Any) -> tuple[str, int]:
    try:
        path = inspect.getsourcefile(fn) or "<unknown>"
        _, first = inspect.getsourcelines(fn)
    except (OSError, TypeError):
        raise InputError(f"kernel {getattr(fn, '__qualname__', fn)!r}: its source is not available") from None
    return os.path.basename(path), first


def _where_prefix(fn: Any) -> str:
    """``"kernel FILE:LINE: "``, the start of an error message about ``fn`` (its source read once)."""
    file, first = _where(fn)
    return f"kernel {file}:{first}: "


class _FunctionTranslator:
    """Translates one Python kernel function (one specialisation) into one C function."""

    def __init__(self, ctx: _FileContext, fn: Any, cname: str, bindings: list[Any], top: bool) -> None:
        self.ctx, self.fn, self.cname, self.top = ctx, fn, cname, top
        ks = kernel_source(fn)
        check_subset(ks)  # the subset the lanes take too; C's own limits are checked below
        self.file, first = os.path.basename(ks.filename), ks.first_line
        src = textwrap.dedent(inspect.getsource(fn))
        tree = ast.parse(src)
        ast.increment_lineno(tree, first - 1)
        fdef = tree.body[0]
        if not isinstance(fdef, ast.FunctionDef):
            self.fail(tree.body[0], "a kernel that is not a plain function")
        self.fdef = fdef
        self.globals = fn.__globals__
        if fn.__closure__:
            self.fail(fdef, "a closure (a kernel must read module-level names only)")
        self.env: dict[str, Any] = {}
        self.locals: dict[str, str] = {}  # C locals -> type
        self.used: set[str] = set()
        self.written: set[str] = set()  # array parameters written
        self.returns: str | None = None
        self.params_c: list[tuple[str, str]] = []  # (C declaration, name)
        self.param_types: dict[str, str] = {}
        stores: dict[str, int] = {}
        for n in ast.walk(fdef):
            if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
                stores[n.id] = stores.get(n.id, 0) + 1
            if isinstance(n, ast.AugAssign) and isinstance(n.target, ast.Name):
                stores[n.target.id] = stores.get(n.target.id, 0) + 1
        self.multi = {k for k, v in stores.items() if v > 1}
        self.holds: dict[str, tuple[str, str]] = {}  # local -> (C element, field) it holds (integral fields)
        self._bind(bindings)

    # -- errors ------------------------------------------------------------------------------
    def fail(self, node: ast.AST, what: str, hint: str = "") -> None:
        line = getattr(node, "lineno", 0)
        raise InputError(
            f"kernel {self.file}:{line}: {what} is not in the kernel subset" + (f" ({hint})" if hint else "")
        )

    def ident(self, node: ast.AST, name: str) -> str:
        return c_identifier(name, f"kernel {self.file}:{getattr(node, 'lineno', 0)}: ")

    # -- parameters ------------------------------------------------------------------------------
    def _bind(self, bindings: list[Any]) -> None:
        a = self.fdef.args
        if a.vararg or a.kwarg or a.kwonlyargs or a.defaults or a.posonlyargs:
            self.fail(self.fdef, "a default, *args or keyword-only argument")
        names = [x.arg for x in a.args]
        if len(names) != len(bindings):
            self.fail(self.fdef, f"a call with {len(bindings)} arguments of a kernel taking {len(names)}")
        for name, b in zip(names, bindings, strict=True):
            self.ident(self.fdef, name)
            if isinstance(b, Vec):
                b = Vec(b.which, name)
                self.params_c.append((f"{self._struct(b.which)} *{name}", name))
            elif isinstance(b, Array):
                b = Array(name, b.const, b.length, param=name)
                self.params_c.append(("", name))  # const-ness decided after the body
            elif isinstance(b, Expr):
                ctype = "real" if b.ty == REAL else "int"
                self.params_c.append((f"{ctype} {name}", name))
                self.param_types[name] = b.ty
                b = Expr(name, b.ty)
            elif b is None:  # a kernel argument the C does not have (t, x): refused when read
                pass
            self.env[name] = b

    def _struct(self, which: str) -> str:
        t = f"{self.ctx.prefix}_{'params' if which == 'params' else 'state'}"
        return f"const {t}" if which == "params" else t

    # -- driver ------------------------------------------------------------------------------
    def run(self) -> tuple[str, Cost]:
        body = self.fdef.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            body = body[1:]  # the docstring
        lines, cost = self.block(body, 1)
        ret = "void" if self.returns is None else ("real" if self.returns == REAL else "int")
        decls = []
        for decl, name in self.params_c:
            if not decl:  # an array: const unless this function (or one it calls) writes it
                decls.append(f"{'' if name in self.written else 'const '}real *{name}")
            else:
                decls.append(decl)
        head = f"static {ret} {self.cname}({', '.join(decls) or 'void'})"
        pre = []
        for name, ty in self.locals.items():
            zero = "RF_L(0.0)" if ty == REAL else "0"
            pre.append(f"    {'real' if ty == REAL else 'int'} {name} = {zero};")
        unused = [n for _, n in self.params_c if n not in self.used]
        unused += [n for n in self.locals if n not in self.used]
        pre += [f"    (void){n};" for n in unused]
        code = head + "\n{\n" + "\n".join(pre + lines) + "\n}\n"
        return code, cost

    # -- statements --------------------------------------------------------------------------
    def block(self, stmts: list[ast.stmt], depth: int) -> tuple[list[str], Cost]:
        lines: list[str] = []
        cost = Cost()
        for idx, st in enumerate(stmts):
            out, c = self.stmt(st, depth, stmts[idx + 1 :])
            lines += out
            cost = cost + c
        return lines, cost

    def stmt(self, st: ast.stmt, depth: int, rest: list[ast.stmt]) -> tuple[list[str], Cost]:
        ind = "    " * depth
        if isinstance(st, ast.Pass):
            return [], Cost()
        if isinstance(st, ast.Expr):
            if isinstance(st.value, ast.Constant) and isinstance(st.value.value, str):
                return [], Cost()  # a string statement (comment): not copied
            if isinstance(st.value, ast.Call):
                e = self.call(st.value, statement=True)
                return [f"{ind}{e.c};"], e.cost
            self.fail(st, "an expression statement")
        if isinstance(st, ast.Assign):
            return self.assign(st, ind, rest)
        if isinstance(st, ast.AugAssign):
            return self.augassign(st, ind)
        if isinstance(st, ast.For):
            return self.for_(st, depth)
        if isinstance(st, ast.If):
            cond = self.boolean(st.test)
            self.holds.clear()
            a, ca = self.block(st.body, depth + 1)
            self.holds.clear()
            b, cb = self.block(st.orelse, depth + 1) if st.orelse else ([], Cost())
            self.holds.clear()
            out = [f"{ind}if ({cond.c}) {{", *a]
            if st.orelse:
                out += [f"{ind}}} else {{", *b]
            out.append(f"{ind}}}")
            return out, cond.cost + ca.maximum(cb)
        if isinstance(st, ast.Return):
            if not self.top and st.value is not None:
                e = self.scalar(st.value)
                ty = REAL if e.ty == REAL else INT
                if self.returns not in (None, ty):
                    self.fail(st, "returns of different types")
                self.returns = ty
                return [f"{ind}return {e.c};"], e.cost
            if st.value is not None:
                self.fail(st, "a kernel that returns a value")
            return [f"{ind}return;"], Cost()
        if isinstance(st, ast.Break | ast.Continue):
            return [f"{ind}{'break' if isinstance(st, ast.Break) else 'continue'};"], Cost()
        self.fail(st, f"'{_construct(st)}'")
        raise AssertionError

    def assign(self, st: ast.Assign, ind: str, rest: list[ast.stmt]) -> tuple[list[str], Cost]:
        if len(st.targets) != 1:
            self.fail(st, "a chained assignment a = b = c")
        tgt = st.targets[0]
        if isinstance(tgt, ast.Tuple):
            if not isinstance(st.value, ast.Tuple) or len(st.value.elts) != len(tgt.elts):
                self.fail(st, "a tuple assignment from something other than a tuple of as many values")
            names = {n.id for t in tgt.elts for n in ast.walk(t) if isinstance(n, ast.Name)}
            reads = {n.id for v in st.value.elts for n in ast.walk(v) if isinstance(n, ast.Name)}
            if names & reads:
                self.fail(st, "a tuple assignment that swaps values")
            out: list[str] = []
            cost = Cost()
            for t, v in zip(tgt.elts, st.value.elts, strict=True):
                o, c = self.assign(ast.copy_location(ast.Assign(targets=[t], value=v), st), ind, rest)
                out += o
                cost = cost + c
            return out, cost
        if isinstance(tgt, ast.Name):
            return self.assign_name(tgt, st.value, ind, rest, st)
        if isinstance(tgt, ast.Subscript):
            elem, info = self.element(tgt, store=True)
            return self.store(elem, info, st.value, ind, st)
        self.fail(st, "an assignment to an attribute")
        raise AssertionError

    def assign_name(self, tgt: ast.Name, value: ast.expr, ind: str, rest: list[ast.stmt], st: ast.stmt):
        name = tgt.id
        v = self.value(value)
        old = self.env.get(name)
        if isinstance(v, Size) and (name in self.multi or name in self.locals):
            v = self._as_expr(v, value)  # an integer the function changes: a C variable
        if not isinstance(v, Expr):  # a compile-time binding: a size, a view, offsets, a helper
            if name in self.locals or (old is not None and old != v):
                self.fail(st, f"rebinding {name!r} (a size, view or offsets) to another value")
            self.env[name] = v
            return [], Cost()
        self.ident(tgt, name)
        scalars = {**self.param_types, **self.locals}
        if name in scalars:
            if _ctype(scalars[name]) != _ctype(v.ty):
                self.fail(st, f"{name!r} assigned an {_ctype(v.ty)} after a {_ctype(scalars[name])}")
            ty = scalars[name]
        elif old is not None:
            self.fail(st, f"assigning {name!r}, which is bound to {_describe(old)}")
            raise AssertionError
        else:
            ty = self.locals[name] = v.ty
        self.env[name] = Expr(name, ty)
        # a compensated update through a local: g = G[k] + inc; ...; G[k] = g
        pend = None
        if self.ctx.precision == "float" and isinstance(value, ast.BinOp) and isinstance(value.op, ast.Add):
            pend = self._pending_accumulation(name, value, rest)
        self.holds.pop(name, None)
        if pend is not None:
            elem, comp, inc, fname = pend
            self.ctx.helpers.add("rf_kadd")
            self.holds[name] = (elem, fname)
            lines = [f"{ind}rf_kadd(&{elem}, &{comp}, {self._convert(inc, REAL)});", f"{ind}{name} = {elem};"]
            return lines, inc.cost + _flop(4)
        line = f"{ind}{name} = {self._convert(v, ty)};"
        if isinstance(value, ast.Subscript) and self.ctx.precision == "float":
            elem, info = self.element(value, store=False, quiet=True)
            if info is not None and info[0] == "state" and info[1] in self.ctx.integral:
                self.holds[name] = (elem, info[1])
        return [line], v.cost

    def _pending_accumulation(self, name: str, value: ast.BinOp, rest: list[ast.stmt]):
        spine, first = _add_spine(value)
        if isinstance(first, ast.Name) and first.id in self.holds:  # j = state[S.J + i]; j = j + inc
            elem, fname = self.holds[first.id]
            info: tuple | None = ("state", fname)
        elif isinstance(first, ast.Subscript):
            elem, info = self.element(first, store=False, quiet=True)
        else:
            return None
        if info is None or info[0] != "state" or info[1] not in self.ctx.integral:
            return None
        for st in rest:  # the store of the local into the same element, with nothing in between
            if isinstance(st, ast.Assign) and len(st.targets) == 1 and isinstance(st.targets[0], ast.Subscript):
                e2, i2 = self.element(st.targets[0], store=False, quiet=True)
                if e2 == elem and isinstance(st.value, ast.Name) and st.value.id == name:
                    inc = self._increment(spine)
                    return elem, _comp_of(elem, info), inc, info[1]
                if i2 is not None and i2[1] == info[1]:
                    return None
            if any(isinstance(n, ast.Name) and n.id == name and isinstance(n.ctx, ast.Store) for n in ast.walk(st)):
                return None
            if not isinstance(st, ast.Assign | ast.AugAssign | ast.Expr):
                return None
        return None

    def _increment(self, spine: list[tuple[str, ast.expr]]) -> Expr:
        acc: Expr | None = None
        for op, node in spine:
            e = self.scalar(node)
            if acc is None:
                acc = e if op == "+" else self._unary_minus(e)
            else:
                acc = self._binop(op, acc, e, node)
        assert acc is not None
        return acc

    def store(self, elem: str, info: tuple | None, value: ast.expr, ind: str, st: ast.stmt):
        v = self.scalar(value)
        if self.ctx.precision == "float" and info is not None and info[0] == "state" and info[1] in self.ctx.integral:
            comp = _comp_of(elem, info)
            if isinstance(value, ast.BinOp) and isinstance(value.op, ast.Add):
                spine, first = _add_spine(value)
                old_c = None
                if isinstance(first, ast.Name) and self.holds.get(first.id, ("",))[0] == elem:
                    old_c = elem
                elif isinstance(first, ast.Subscript):
                    e1, _ = self.element(first, store=False, quiet=True)
                    old_c = e1 if e1 == elem else None
                if old_c is not None:
                    inc = self._increment(spine)
                    self.ctx.helpers.add("rf_kadd")
                    self._forget(info[1])
                    return [f"{ind}rf_kadd(&{elem}, &{comp}, {inc.c});"], inc.cost + _flop(4)
            if isinstance(value, ast.Name) and self.holds.get(value.id, ("",))[0] == elem:  # G[k] = g after rf_kadd
                return [f"{ind}{elem} = {value.id};"], v.cost
            self._forget(info[1])
            return [f"{ind}{elem} = {self._convert(v, REAL)};", f"{ind}{comp} = RF_L(0.0);"], v.cost
        if info is not None and info[0] == "state":
            self._forget(info[1])
        return [f"{ind}{elem} = {self._convert(v, REAL)};"], v.cost

    def _forget(self, fname: str) -> None:
        for k in [k for k, (_, f) in self.holds.items() if f == fname]:
            del self.holds[k]

    def augassign(self, st: ast.AugAssign, ind: str) -> tuple[list[str], Cost]:
        op = _BINOPS.get(type(st.op))
        if op not in ("+", "-", "*", "/"):
            self.fail(st, f"'{_construct(st.op)}='")
        v = self.scalar(st.value)
        if isinstance(st.target, ast.Name):
            cur = self.env.get(st.target.id)
            scalars = {**self.param_types, **self.locals}
            if not isinstance(cur, Expr) or st.target.id not in scalars:
                self.fail(st, f"augmented assignment of {st.target.id!r}, which is not a local scalar")
            ty = scalars[st.target.id]
            if ty != REAL and (v.ty == REAL or op == "/"):
                self.fail(st, f"'{op}=' of a real into the integer {st.target.id!r}")
            self.used.add(st.target.id)
            self.holds.pop(st.target.id, None)
            cost = v.cost + (_flop() if ty == REAL else Cost())
            return [f"{ind}{st.target.id} {op}= {self._convert(v, ty)};"], cost
        if not isinstance(st.target, ast.Subscript):
            self.fail(st, "an augmented assignment of an attribute")
        elem, info = self.element(st.target, store=True)
        cost = v.cost + _flop() + (Cost(divisions=Poly.const(1)) if op == "/" else Cost())
        if info is not None and info[0] == "state":
            self._forget(info[1])
            if self.ctx.precision == "float" and info[1] in self.ctx.integral:
                comp = _comp_of(elem, info)
                if op in ("+", "-"):
                    inc = v if op == "+" else self._unary_minus(v)
                    self.ctx.helpers.add("rf_kadd")
                    return [f"{ind}rf_kadd(&{elem}, &{comp}, {self._convert(inc, REAL)});"], inc.cost + _flop(4)
                return [f"{ind}{elem} {op}= {self._convert(v, REAL)};", f"{ind}{comp} = RF_L(0.0);"], cost
        return [f"{ind}{elem} {op}= {self._convert(v, REAL)};"], cost

    def for_(self, st: ast.For, depth: int) -> tuple[list[str], Cost]:
        ind = "    " * depth
        if st.orelse:
            self.fail(st, "'for ... else'")
        it = self.value(st.iter) if not _is_range(st.iter, self) else None
        self.holds.clear()
        if isinstance(it, ConstTuple):  # unrolled
            out: list[str] = []
            cost = Cost()
            if any(isinstance(n, ast.Break | ast.Continue) for n in ast.walk(st)):
                self.fail(st, "break/continue in a loop over a tuple (it is unrolled)")
            tnames = _target_names(st.target, self)
            for item in it.values:
                vals = item if len(tnames) > 1 else (item,)
                if len(vals) != len(tnames):
                    self.fail(st, "a loop target that does not match the tuple's items")
                saved = {n: self.env.get(n) for n in tnames}
                for n, val in zip(tnames, vals, strict=True):
                    if n in self.locals:
                        self.fail(st, f"the loop variable {n!r} is also a local")
                    self.env[n] = _constant(val, st, self)
                lines, c = self.block(st.body, depth)
                out += lines
                cost = cost + c
                for n, val in saved.items():
                    if val is None:
                        self.env.pop(n, None)
                    else:
                        self.env[n] = val
            self.holds.clear()
            return out, cost
        if it is not None:
            self.fail(st, "a loop over something other than range() or a module-level tuple of constants")
        call = st.iter
        assert isinstance(call, ast.Call)
        if call.keywords or not 1 <= len(call.args) <= 3:
            self.fail(st, "range() with keywords or more than three arguments")
        args = [self.value(a) for a in call.args]
        if len(args) == 1:
            start, stop, step = Size(Poly()), args[0], Size(Poly.const(1))
        elif len(args) == 2:
            start, stop, step = args[0], args[1], Size(Poly.const(1))
        else:
            start, stop, step = args
        for a, node in zip((start, stop, step), [None, *call.args], strict=False):
            ok = isinstance(a, Size) or (isinstance(a, Expr) and a.ty in (INT, BOOL))
            if not ok:
                self.fail(node or st, "a range() bound that is not an integer")
        if not (isinstance(step, Size) and step.poly.is_const() and step.poly.value({}) != 0):
            self.fail(st, "a range() step that is not a non-zero integer constant")
        if not (isinstance(start, Size) and isinstance(stop, Size)):
            self.fail(st, "a loop whose trip count is not a size (the operation count needs it)")
        stepv = step.poly.value({})
        if not isinstance(st.target, ast.Name):
            self.fail(st, "a range() loop with a tuple target")
        var = self.ident(st.target, st.target.id)
        cur = self.env.get(var)
        if cur is not None and not (isinstance(cur, Expr) and self.locals.get(var) == INT):
            self.fail(st, f"the loop variable {var!r} is also bound to a non-integer")
        self.locals[var] = INT
        self.env[var] = Expr(var, INT)
        self.used.add(var)
        lines, c = self.block(st.body, depth + 1)
        self.holds.clear()
        trips = stop.poly - start.poly
        if stepv != 1:
            q = trips.floordiv(abs(stepv)) if stepv > 0 else None
            if q is None:
                self.fail(st, "a range() step whose trip count is not an exact size")
            trips = q
        s0, s1 = start.poly.c(), stop.poly.c()
        cond = f"{var} < {s1}" if stepv > 0 else f"{var} > {s1}"
        inc = "++" + var if stepv == 1 else f"{var} += {stepv}"
        return [f"{ind}for ({var} = {s0}; {cond}; {inc}) {{", *lines, f"{ind}}}"], c.times(trips)

    # -- expressions -------------------------------------------------------------------------
    def scalar(self, node: ast.expr) -> Expr:
        return self._as_expr(self.value(node), node)

    def _as_expr(self, v: Any, node: ast.AST) -> Expr:
        if isinstance(v, Size):
            return Expr(_paren_size(v.poly), INT, PRIMARY)
        if not isinstance(v, Expr):
            self.fail(node, f"{_describe(v)} where a number is needed")
        return v

    def boolean(self, node: ast.expr) -> Expr:
        e = self.scalar(node)
        if e.ty == REAL:  # a real as a condition: != 0, as Python
            return Expr(f"{_par(e, 9)} != RF_L(0.0)", BOOL, 9, e.cost + _flop())
        return e

    def value(self, node: ast.expr) -> Any:
        if isinstance(node, ast.Constant):
            return _constant(node.value, node, self)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.BinOp):
            return self.binop(node)
        if isinstance(node, ast.UnaryOp):
            return self.unary(node)
        if isinstance(node, ast.Compare):
            return self.compare(node)
        if isinstance(node, ast.BoolOp):
            op = "&&" if isinstance(node.op, ast.And) else "||"
            parts = [self.scalar(v) for v in node.values]
            if any(p.ty == REAL for p in parts):
                self.fail(node, f"'{'and' if op == '&&' else 'or'}' of reals (only of conditions)")
            cost = sum((p.cost for p in parts), Cost())
            return Expr(f" {op} ".join(_par(p, 6) for p in parts), BOOL, _PREC[op], cost)  # (a && b) || c
        if isinstance(node, ast.IfExp):
            c = self.boolean(node.test)
            a, b = self.scalar(node.body), self.scalar(node.orelse)
            ty = REAL if REAL in (a.ty, b.ty) else (INT if INT in (a.ty, b.ty) else BOOL)
            text = f"{_par(c, 4)} ? {self._convert(a, ty, 3)} : {self._convert(b, ty, 3)}"
            return Expr(text, ty, 3, c.cost + a.cost.maximum(b.cost) + _conv_cost(a, ty) + _conv_cost(b, ty))
        if isinstance(node, ast.Call):
            return self.call(node)
        if isinstance(node, ast.Subscript):
            return self.subscript(node)
        if isinstance(node, ast.Attribute):
            return self.attribute(node)
        self.fail(node, f"'{_construct(node)}'")
        raise AssertionError

    def name(self, node: ast.Name) -> Any:
        n = node.id
        if n in self.env:
            v = self.env[n]
            if v is None:
                why = (
                    "the law's reads do not name x_m, so the C step gets no reference signals"
                    if n == "ref"
                    else f"the exported step has no {n}: t and x are not its inputs"
                )
                self.fail(node, f"reading {n!r} ({why})")
            if isinstance(v, Expr) and v.c == n:
                self.used.add(n)
            if isinstance(v, Array) and v.param is not None:
                self.used.add(v.param)
            if isinstance(v, Vec):
                self.used.add(v.name)
            return v
        if n in ("True", "False"):
            return Expr("1" if n == "True" else "0", BOOL)
        if n in self.globals:
            return self.global_(node, self.globals[n])
        import builtins

        if hasattr(builtins, n) and n in ("range", "min", "max", "abs", "int", "float", "len", "bool"):
            return Builtin(n)
        self.fail(node, f"the name {n!r}")
        raise AssertionError

    def global_(self, node: ast.AST, obj: Any) -> Any:
        if obj is math:
            return Module("math")
        if obj is np:
            return Module("numpy")
        if isinstance(obj, bool):
            return Expr("1" if obj else "0", BOOL)
        if isinstance(obj, int | float | np.integer | np.floating):
            return _constant(obj, node, self)
        if isinstance(obj, tuple) and _flat_constants(obj):
            return ConstTuple(obj)
        if hasattr(obj, "py_func"):
            for lay in _layouts_near(self.globals):
                if lay._index is obj:
                    return ("index", lay)
            return Func(obj)
        self.fail(node, f"the global {getattr(node, 'id', '?')!r} ({type(obj).__name__})")
        raise AssertionError

    def attribute(self, node: ast.Attribute) -> Any:
        base = self.value(node.value)
        if isinstance(base, Offsets):
            f = _field(base.layout, node.attr)
            if f is None:
                self.fail(node, f"{node.attr!r}, which layout {base.layout.name} does not have")
            if f.dim:
                return Size(Poly.sym(self.ctx.sizes[f.name]))
            return FieldRef(base.which, f.name)
        if isinstance(base, Module):
            mod = math if base.name == "math" else np
            val = getattr(mod, node.attr, None)
            if node.attr in ("pi", "e", "inf", "tau") and isinstance(val, float):
                return _constant(val, node, self)
            return ("libm", base.name, node.attr)
        if isinstance(base, Array | Vec) and node.attr == "shape":
            return ("shape", base)
        self.fail(node, f"the attribute .{node.attr}")
        raise AssertionError

    def subscript(self, node: ast.Subscript) -> Any:
        base = self.value(node.value)
        if isinstance(base, tuple) and base[0] == "shape":
            idx = node.slice
            if not (isinstance(idx, ast.Constant) and idx.value == 0):
                self.fail(node, ".shape[k] for k other than 0")
            return self._length(base[1], node)
        if isinstance(node.slice, ast.Slice):
            return self.view(node, base)
        elem, info = self.element(node, store=False)
        ty = REAL
        if info is not None and info[0] == "params":
            self.ctx.int_reads.setdefault(info[1], True)
            parent = getattr(node, "_rf_parent_int", False)
            if not parent:
                self.ctx.int_reads[info[1]] = False
        return Expr(elem, ty)

    def _length(self, base: Any, node: ast.AST) -> Size:
        if isinstance(base, Array) and base.length is not None:
            return Size(base.length)
        self.fail(node, "the length of an array whose size is not known")
        raise AssertionError

    def view(self, node: ast.Subscript, base: Any) -> Array:
        sl = node.slice
        assert isinstance(sl, ast.Slice)
        if sl.step is not None or sl.lower is None or sl.upper is None:
            self.fail(node, "a slice without both bounds, or with a step")
        if isinstance(base, Vec):
            ref, rest = self.offset_sum(sl.lower, base)
            ref2, rest2 = self.offset_sum(sl.upper, base)
            if ref2 != ref:
                self.fail(node, "a slice across fields")
            length = _size_diff(rest2, rest)
            self._check_view(node, base.which, ref.name, rest, length)
            ptr = f"{base.name}->{ref.name}"
            off = rest.c if rest is not None else ""
            if off in ("", "0"):
                c_base, off = ptr, ""
            else:
                c_base = f"({ptr} + {off})"
            return Array(c_base, base.which == "params", length, base.which, ref.name, off, fieldptr=ptr)
        if isinstance(base, Array):
            lo_v, hi = self.value(sl.lower), self.value(sl.upper)
            lo = self._as_expr(lo_v, sl.lower)
            length = None
            if isinstance(lo_v, Size) and isinstance(hi, Size):
                length = hi.poly - lo_v.poly
            off = lo.c if lo.c != "0" else ""
            c_base = base.base if not off else f"({base.base} + {off})"
            if base.param is not None:  # a view of a helper's array parameter: a plain pointer
                return Array(c_base, base.const, length, param=base.param)
            return Array(c_base, base.const, length, base.which, base.field, _join_off(base.offset, off),
                         fieldptr=base.fieldptr)  # fmt: skip
        self.fail(node, "a slice of something other than a parameter, state or array")
        raise AssertionError

    def _check_view(self, node: ast.AST, which: str, fname: str, rest: Expr | None, length: Poly | None) -> None:
        """Refuse a view whose bounds are not sizes, or that reaches past its field's end."""
        lay = self.ctx.params_layout if which == "params" else self.ctx.state_layout
        size = lay.sizes(self.ctx.dims)[fname]
        if length is None:
            self.fail(node, "a view whose length is not a size")
        start = 0
        if rest is not None:
            poly = getattr(rest, "_poly", None)
            if poly is None:
                self.fail(node, "a view whose start is not a size")
            start = poly.value(self.ctx.macro_env())
        n = length.value(self.ctx.macro_env()) if length is not None else 0
        if start < 0 or start + n > size:
            self.fail(node, f"a view of {fname} past its end ({start}..{start + n} of {size})")

    def offset_sum(self, node: ast.expr, vec: Vec) -> tuple[FieldRef, Expr | None]:
        """Split ``P.K + i + 1`` into the field reference and the rest (None when there is none)."""
        terms: list[tuple[str, ast.expr]] = []

        def walk(n: ast.expr, sign: str) -> None:
            if isinstance(n, ast.BinOp) and isinstance(n.op, ast.Add):
                walk(n.left, sign)
                walk(n.right, sign)
            elif isinstance(n, ast.BinOp) and isinstance(n.op, ast.Sub) and sign == "+":
                walk(n.left, sign)
                terms.append(("-", n.right))
            else:
                terms.append((sign, n))

        walk(node, "+")
        refs = []
        rest: list[tuple[str, Any, ast.expr]] = []
        for sign, t in terms:
            v = self.value(t)
            if isinstance(v, FieldRef):
                if sign != "+":
                    self.fail(node, "subtracting a field's offset")
                refs.append(v)
            else:
                rest.append((sign, v, t))
        if len(refs) != 1:
            self.fail(node, f"an index of {vec.name} that is not one field's offset plus an integer")
        ref = refs[0]
        if ref.which != vec.which:
            self.fail(node, f"{vec.name} indexed by an offset of the {ref.which} layout")
        if not rest:
            return ref, None
        poly: Poly | None = Poly()
        acc: Expr | None = None
        for sign, v, t in rest:
            if isinstance(v, Size) and poly is not None:
                poly = poly + (v.poly if sign == "+" else v.poly.scale(-1))
            else:
                poly = None
            e = self._as_expr(v, t)
            if e.ty == REAL:
                self.fail(t, "a real number as an index")
            acc = e if acc is None else Expr(f"{acc.c} {sign} {_par(e, 13)}", INT, 12, acc.cost + e.cost)
            if acc is e and sign == "-":
                acc = Expr(f"-{_par(e, UNARY)}", INT, UNARY, e.cost)
        assert acc is not None
        if poly is not None:
            acc = Expr(_paren_size(poly), INT, PRIMARY)
            acc._poly = poly  # type: ignore[attr-defined]
        return ref, acc

    def element(self, node: ast.Subscript, store: bool, quiet: bool = False) -> tuple[str, tuple | None]:
        """C text of one element and (vector, field) where it is a field's."""
        try:
            base = self.value(node.value)
        except InputError:
            if quiet:
                return "", None
            raise
        if isinstance(node.slice, ast.Slice | ast.Tuple):
            if quiet:
                return "", None
            self.fail(node, "a slice or a multi-dimensional index where one element is meant")
        if isinstance(base, Vec):
            if store and base.which == "params":
                self.fail(node, "a write into the parameter vector")
            ref, rest = self.offset_sum(node.slice, base)
            lay = self.ctx.params_layout if base.which == "params" else self.ctx.state_layout
            f = _field(lay, ref.name)
            scalar = f is not None and f.size == "1"
            if scalar:
                if rest is not None and rest.c != "0":
                    self.fail(node, f"an index into the scalar field {ref.name}")
                return f"{base.name}->{ref.name}", (base.which, ref.name)
            return f"{base.name}->{ref.name}[{rest.c if rest is not None else 0}]", (base.which, ref.name)
        if isinstance(base, Array):
            idx = self.scalar(node.slice)
            if idx.ty == REAL:
                self.fail(node, "a real number as an index")
            if re.fullmatch(r"\(?-[0-9]+\)?", idx.c):
                self.fail(node, "a negative index (C has no indexing from the end)")
            if store:
                if base.const:
                    self.fail(node, f"a write into {base.base}, which the kernel reads only (an input or parameter)")
                if base.param:
                    self.written.add(base.param)
            if base.fieldptr is not None and base.param is None:
                return f"{base.fieldptr}[{_join_off(base.offset, idx.c)}]", (base.which, base.field)
            return f"{base.base}[{idx.c}]", None
        if quiet:
            return "", None
        self.fail(node, f"indexing {_describe(base)}")
        raise AssertionError

    # arithmetic
    def binop(self, node: ast.BinOp) -> Any:
        op = _BINOPS.get(type(node.op))
        if op is None:
            self.fail(node, f"the operator '{_construct(node.op)}'")
        a, b = self.value(node.left), self.value(node.right)
        if isinstance(a, FieldRef) or isinstance(b, FieldRef):
            self.fail(node, "arithmetic on a field's offset outside an index")
        if isinstance(a, Size) and isinstance(b, Size):
            if op == "+":
                return Size(a.poly + b.poly)
            if op == "-":
                return Size(a.poly - b.poly)
            if op == "*":
                return Size(a.poly * b.poly)
            if op == "//" and b.poly.is_const():
                q = a.poly.floordiv(b.poly.value({}))
                if q is not None:
                    return Size(q)
            if op in ("//", "%") and a.poly.is_const() and b.poly.is_const() and b.poly.value({}) > 0:
                x, y = a.poly.value({}), b.poly.value({})
                return Size(Poly.const(x // y if op == "//" else x % y))
        ea, eb = self._as_expr(a, node.left), self._as_expr(b, node.right)
        if op in ("//", "%"):
            self.fail(node, f"'{op}' of run-time values (only of sizes)")
        if op == "**":
            return self._pow(ea, eb, node)
        return self._binop(op, ea, eb, node)

    def _binop(self, op: str, a: Expr, b: Expr, node: ast.AST) -> Expr:
        real = REAL in (a.ty, b.ty) or op == "/"
        ty = REAL if real else INT
        p = _PREC[op]
        left = self._convert(a, ty, p)
        right = self._convert(b, ty, p + 1)
        cost = a.cost + b.cost + _conv_cost(a, ty) + _conv_cost(b, ty)
        if real:
            cost = cost + _flop()
            if op == "/":
                cost = cost + Cost(divisions=Poly.const(1))
        return Expr(f"{left} {op} {right}", ty, p, cost)

    def _pow(self, a: Expr, b: Expr, node: ast.AST) -> Expr:
        if b.c == "2" and b.ty == INT:
            if a.ty != REAL:
                return Expr(f"{_par(a, 13)} * {_par(a, 14)}", INT, 13, a.cost)
            return Expr(f"{_par(a, 13)} * {_par(a, 14)}", REAL, 13, a.cost + _flop())
        fn = "powf" if self.ctx.precision == "float" else "pow"
        cost = a.cost + b.cost + Cost(calls={"pow": Poly.const(1)})
        return Expr(f"{fn}({self._convert(a, REAL, 0)}, {self._convert(b, REAL, 0)})", REAL, PRIMARY, cost)

    def _unary_minus(self, e: Expr) -> Expr:
        return Expr(
            f"-{_par(e, UNARY)}", e.ty if e.ty != BOOL else INT, UNARY, e.cost + (_flop() if e.ty == REAL else Cost())
        )

    def unary(self, node: ast.UnaryOp) -> Any:
        if isinstance(node.op, ast.Not):
            e = self.boolean(node.operand)
            return Expr(f"!{_par(e, UNARY)}", BOOL, UNARY, e.cost)
        v = self.value(node.operand)
        if isinstance(v, Size) and isinstance(node.op, ast.USub):
            return Size(v.poly.scale(-1))
        if isinstance(node.op, ast.UAdd):
            return self.scalar(node.operand)
        if isinstance(node.op, ast.USub):
            e = self.scalar(node.operand)
            if e.c.startswith("RF_L(") and e.prec == PRIMARY:  # a negative literal
                return (
                    Expr(f"RF_L(-{e.c[5:]}", REAL, PRIMARY)
                    if not e.c.startswith("RF_L(-")
                    else Expr("RF_L(" + e.c[6:], REAL, PRIMARY)
                )
            if e.c == "INFINITY":
                return Expr("-INFINITY", REAL, UNARY)
            return self._unary_minus(e)
        self.fail(node, f"the operator '{_construct(node.op)}'")
        raise AssertionError

    def compare(self, node: ast.Compare) -> Expr:
        if len(node.ops) != 1:
            self.fail(node, "a chained comparison")
        op = _CMPOPS.get(type(node.ops[0]))
        if op is None:
            self.fail(node, f"the comparison '{_construct(node.ops[0])}'")
        a, b = self.scalar(node.left), self.scalar(node.comparators[0])
        real = REAL in (a.ty, b.ty)
        ty = REAL if real else INT
        p = _PREC[op]
        cost = a.cost + b.cost + _conv_cost(a, ty) + _conv_cost(b, ty) + (_flop() if real else Cost())
        return Expr(f"{self._convert(a, ty, p)} {op} {self._convert(b, ty, p + 1)}", BOOL, p, cost)

    def _convert(self, e: Expr, ty: str, prec: int = 0) -> str:
        """C text of ``e`` as a ``ty`` operand of an operator of precedence ``prec``."""
        if ty == REAL and e.ty != REAL:
            if re.fullmatch(r"-?[0-9]+", e.c):
                return f"RF_L({e.c}.0)" if not e.c.startswith("-") else f"RF_L({e.c}.0)"
            return f"(real){_par(e, UNARY)}"
        return _par(e, prec)

    # calls
    def call(self, node: ast.Call, statement: bool = False) -> Any:
        if node.keywords:
            self.fail(node, "a call with keyword arguments")
        if any(isinstance(a, ast.Starred) for a in node.args):
            self.fail(node, "a call with *args")
        fn = self.value(node.func)
        if isinstance(fn, tuple) and fn[0] == "index":
            return self.index_call(node, fn[1])
        if isinstance(fn, Func):
            return self.helper_call(node, fn, statement)
        if isinstance(fn, Builtin):
            return self.builtin(node, fn.name)
        if isinstance(fn, tuple) and fn[0] == "libm":
            return self.libm(node, fn[1], fn[2])
        self.fail(node, f"a call of {_describe(fn)}")
        raise AssertionError

    def index_call(self, node: ast.Call, lay: Layout) -> Offsets:
        if not node.args:
            self.fail(node, "an index function called without its vector")
        vec = self.value(node.args[0])
        if not isinstance(vec, Vec):
            self.fail(node, f"{lay.name}'s index function on something other than the parameter or state vector")
        own = self.ctx.params_layout if vec.which == "params" else self.ctx.state_layout
        if own.fields[: len(lay.fields)] != lay.fields:
            self.fail(node, f"layout {lay.name} on the {vec.which} of a controller whose layout does not start with it")
        if lay.mutable != (vec.which == "state"):
            self.fail(node, f"layout {lay.name} on the {vec.which} vector")
        dims = [self.value(a) for a in node.args[1:]]
        if len(dims) != len(lay.dims):
            self.fail(node, f"{lay.name}'s index function with {len(dims)} sizes (it takes {', '.join(lay.dims)})")
        for d, name, a in zip(dims, lay.dims, node.args[1:], strict=True):
            want = Poly.sym(self.ctx.sizes[name]) if name in self.ctx.sizes else None
            if not isinstance(d, Size) or want is None or d.poly != want:
                self.fail(a, f"the size {name} of {lay.name} given as something other than {name}")
        return Offsets(lay, vec.which)

    def helper_call(self, node: ast.Call, fn: Func, statement: bool) -> Expr:
        args: list[Any] = []
        for a in node.args:
            if isinstance(a, ast.Name) and a.id in self.env and self.env[a.id] is None:
                args.append(None)  # t or x: passed on, refused where read
                continue
            v = self.value(a)
            if isinstance(v, Expr):
                args.append(v)
            elif isinstance(v, Size | Vec | Offsets | Array):
                args.append(v)
            else:
                self.fail(a, f"passing {_describe(v)} to a kernel")
        cname, tr = self.ctx_translate(fn.dispatcher, args, node)
        c_args = []
        cost = Cost()
        for v, (decl, pname) in zip([x for x in args], tr.all_params, strict=True):
            if decl is None:
                continue
            if isinstance(v, Vec):
                c_args.append(v.name)
                self.used.add(v.name)
            elif isinstance(v, Array):
                if pname in tr.written and v.const:
                    self.fail(node, f"passing the read-only {v.base} to {cname}, which writes its {pname}")
                if pname in tr.written and v.param:
                    self.written.add(v.param)
                if pname in tr.written and v.which == "state" and v.field in self.ctx.integral:
                    self.fail(node, f"passing the running sum {v.field} to {cname}, which writes it")
                if v.which == "params" and v.field is not None:
                    self.ctx.int_reads[v.field] = False
                c_args.append(v.base)
            elif isinstance(v, Expr):
                ty = tr.param_types[pname]
                c_args.append(self._convert(v, ty))
                cost = cost + v.cost + _conv_cost(v, ty)
        cost = cost + tr.cost
        ret = tr.returns
        if ret is None and not statement:
            self.fail(node, f"using the result of {cname}, which returns nothing")
        return Expr(f"{cname}({', '.join(c_args)})", ret or INT, PRIMARY, cost)

    def ctx_translate(self, dispatcher: Any, args: list[Any], node: ast.AST) -> tuple[str, Any]:
        return _specialise(self.ctx, dispatcher, args, node, self)

    def builtin(self, node: ast.Call, name: str) -> Any:
        args = node.args
        if name in ("min", "max"):
            if len(args) != 2:
                self.fail(node, f"{name}() of other than two values")
            va, vb = self.value(args[0]), self.value(args[1])
            if isinstance(va, Size) and isinstance(vb, Size) and va.poly.is_const() and vb.poly.is_const():
                f = min if name == "min" else max
                return Size(Poly.const(f(va.poly.value({}), vb.poly.value({}))))
            a, b = self._as_expr(va, args[0]), self._as_expr(vb, args[1])
            real = REAL in (a.ty, b.ty)
            helper = ("rf_" if real else "rf_i") + name
            self.ctx.helpers.add(helper)
            ty = REAL if real else INT
            cost = a.cost + b.cost + _conv_cost(a, ty) + _conv_cost(b, ty) + (_flop() if real else Cost())
            return Expr(f"{helper}({self._convert(a, ty)}, {self._convert(b, ty)})", ty, PRIMARY, cost)
        if name == "abs":
            if len(args) != 1:
                self.fail(node, "abs() of other than one value")
            a = self.scalar(args[0])
            if a.ty != REAL:
                self.fail(node, "abs() of an integer")
            fn = "fabsf" if self.ctx.precision == "float" else "fabs"
            return Expr(f"{fn}({a.c})", REAL, PRIMARY, a.cost + _flop())
        if name == "int":
            if len(args) != 1:
                self.fail(node, "int() of other than one value")
            args[0]._rf_parent_int = True  # type: ignore[attr-defined]
            v = self.value(args[0])
            if isinstance(v, Size):
                return v
            a = self._as_expr(v, args[0])
            if a.ty != REAL:
                return Expr(a.c, INT, a.prec, a.cost)
            return Expr(f"(int){_par(a, UNARY)}", INT, UNARY, a.cost)
        if name in ("float", "bool"):
            if len(args) != 1:
                self.fail(node, f"{name}() of other than one value")
            a = self.scalar(args[0])
            if name == "bool":
                return self.boolean(args[0])
            return Expr(self._convert(a, REAL, UNARY), REAL, UNARY, a.cost + _conv_cost(a, REAL))
        if name == "len":
            if len(args) != 1:
                self.fail(node, "len() of other than one value")
            return self._length(self.value(args[0]), node)
        self.fail(node, f"{name}() outside a for statement")
        raise AssertionError

    def libm(self, node: ast.Call, module: str, attr: str) -> Expr:
        if module == "numpy" and attr in ("float64", "float32", "double"):
            a = self.scalar(node.args[0]) if len(node.args) == 1 else self.fail(node, f"np.{attr}() of many values")
            assert a is not None
            return Expr(self._convert(a, REAL, UNARY), REAL, UNARY, a.cost + _conv_cost(a, REAL))
        if module == "numpy" and attr in ("minimum", "maximum", "fmin", "fmax"):
            self.fail(node, f"np.{attr} (write min()/max() of two scalars)")
        if attr not in LIBM or (module == "math" and attr in ("abs", "absolute", "arctan", "arctan2")):
            self.fail(node, f"{module}.{attr}()", "allowed: " + ", ".join(sorted(LIBM)))
        cfn, nargs = LIBM[attr]
        if len(node.args) != nargs:
            self.fail(node, f"{module}.{attr}() with {len(node.args)} arguments")
        es = [self.scalar(a) for a in node.args]
        cost = sum((e.cost + _conv_cost(e, REAL) for e in es), Cost())
        if cfn == "fabs":
            cost = cost + _flop()
        else:
            cost = cost + Cost(calls={cfn: Poly.const(1)})
        name = cfn + ("f" if self.ctx.precision == "float" else "")
        return Expr(f"{name}({', '.join(self._convert(e, REAL) for e in es)})", REAL, PRIMARY, cost)


# -- helpers ---------------------------------------------------------------------------------------

_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//", ast.Mod: "%", ast.Pow: "**"}
_CMPOPS = {ast.Eq: "==", ast.NotEq: "!=", ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">="}


def _construct(node: ast.AST) -> str:
    names = {
        ast.While: "while",
        ast.With: "with",
        ast.Try: "try",
        ast.Raise: "raise",
        ast.Assert: "assert",
        ast.Import: "import",
        ast.ImportFrom: "import",
        ast.Global: "global",
        ast.Nonlocal: "nonlocal",
        ast.FunctionDef: "def",
        ast.ClassDef: "class",
        ast.Lambda: "lambda",
        ast.ListComp: "list comprehension",
        ast.List: "list",
        ast.Dict: "dict",
        ast.Set: "set",
        ast.JoinedStr: "f-string",
        ast.Delete: "del",
        ast.AnnAssign: "annotated assignment",
        ast.Match: "match",
        ast.MatMult: "@",
        ast.BitAnd: "&",
        ast.BitOr: "|",
        ast.BitXor: "^",
        ast.LShift: "<<",
        ast.RShift: ">>",
        ast.Invert: "~",
        ast.Is: "is",
        ast.IsNot: "is not",
        ast.In: "in",
        ast.NotIn: "not in",
        ast.Yield: "yield",
        ast.Await: "await",
        ast.Tuple: "tuple",
        ast.Starred: "*",
        ast.NamedExpr: ":=",
    }
    return names.get(type(node), type(node).__name__)


def _describe(v: Any) -> str:
    if isinstance(v, Vec):
        return f"the {v.which} vector"
    if isinstance(v, Offsets):
        return f"the offsets of {v.layout.name}"
    if isinstance(v, Array):
        return "an array"
    if isinstance(v, Size):
        return "a size"
    if isinstance(v, ConstTuple):
        return "a tuple"
    if isinstance(v, Func):
        return "a kernel"
    if isinstance(v, Builtin):
        return f"{v.name}()"
    if isinstance(v, FieldRef):
        return f"the offset of {v.name}"
    if isinstance(v, tuple) and v and v[0] == "libm":
        return f"{v[1]}.{v[2]}"
    return type(v).__name__


def _ctype(ty: str) -> str:
    return "real" if ty == REAL else "int"


def _par(e: Expr, prec: int) -> str:
    return f"({e.c})" if e.prec < prec else e.c


def _paren_size(p: Poly) -> str:
    text = p.c()
    return text if len(p.terms) <= 1 and " " not in text else f"({text})"


def _conv_cost(e: Expr, ty: str) -> Cost:
    if ty == REAL and e.ty != REAL and not re.fullmatch(r"-?[0-9]+", e.c):
        return _flop()
    return Cost()


def _join_off(a: str, b: str) -> str:
    if not a or a == "0":
        return b or "0"
    if not b or b == "0":
        return a
    return f"{a} + {b}"


def _size_diff(hi: Expr | None, lo: Expr | None) -> Poly | None:
    ph = getattr(hi, "_poly", None) if hi is not None else Poly()
    pl = getattr(lo, "_poly", None) if lo is not None else Poly()
    if ph is None or pl is None:
        return None
    return ph - pl


def _field(lay: Layout, name: str) -> Any:
    for f in lay.fields:
        if f.name == name:
            return f
    return None


def _flat_constants(t: tuple) -> bool:
    def ok(v: Any) -> bool:
        if isinstance(v, tuple):
            return all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
        return isinstance(v, int | float) and not isinstance(v, bool)

    return all(ok(v) for v in t)


def _constant(value: Any, node: ast.AST, tr: _FunctionTranslator) -> Any:
    if isinstance(value, bool):
        return Expr("1" if value else "0", BOOL)
    if isinstance(value, int | np.integer):
        return Size(Poly.const(int(value)))
    if isinstance(value, float | np.floating):
        v = float(value)
        if math.isnan(v):
            tr.fail(node, "a NaN constant")
        if math.isinf(v):
            return Expr("INFINITY" if v > 0 else "-INFINITY", REAL, PRIMARY if v > 0 else UNARY)
        text = repr(v)
        if text.startswith("-"):
            return Expr(f"RF_L({text})", REAL, PRIMARY)
        return Expr(f"RF_L({text})", REAL, PRIMARY)
    tr.fail(node, f"a constant of type {type(value).__name__}")
    raise AssertionError


def _is_range(node: ast.expr, tr: _FunctionTranslator) -> bool:
    return (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id == "range"
        and node.func.id not in tr.env
        and "range" not in tr.globals
    )


def _target_names(t: ast.expr, tr: _FunctionTranslator) -> list[str]:
    if isinstance(t, ast.Name):
        return [tr.ident(t, t.id)]
    if isinstance(t, ast.Tuple) and all(isinstance(x, ast.Name) for x in t.elts):
        return [tr.ident(x, x.id) for x in t.elts]  # type: ignore[attr-defined]
    tr.fail(t, "a loop target other than names")
    raise AssertionError


def _add_spine(node: ast.BinOp) -> tuple[list[tuple[str, ast.expr]], ast.expr]:
    """``a + b - c`` -> ([("+", b), ("-", c)], a): the left-most operand and what is added to it."""
    spine: list[tuple[str, ast.expr]] = []
    cur: ast.expr = node
    while isinstance(cur, ast.BinOp) and isinstance(cur.op, ast.Add | ast.Sub):
        spine.append(("+" if isinstance(cur.op, ast.Add) else "-", cur.right))
        cur = cur.left
    return spine[::-1], cur


def _comp_of(elem: str, info: tuple) -> str:
    """The compensation term of a state element: ``state->G[k]`` -> ``state->c_G[k]``."""
    vec, rest = elem.split("->", 1)
    return f"{vec}->c_{rest}"


def _layouts_near(g: dict[str, Any]) -> list[Layout]:
    out = [v for v in g.values() if isinstance(v, Layout)]
    for v in g.values():  # layouts of imported modules' kernels are found in those modules' globals
        mod = getattr(v, "__dict__", None)
        if isinstance(v, type(math)) and mod is not None:
            out += [x for x in mod.values() if isinstance(x, Layout)]
    return out


@dataclass
class _Spec:
    cname: str
    cost: Cost
    returns: str | None
    written: set[str]
    all_params: list[tuple[str | None, str]]
    param_types: dict[str, str]


def _spec_key(args: list[Any]) -> tuple:
    key: list[Any] = []
    for a in args:
        if isinstance(a, Expr):
            key.append(("e", _ctype(a.ty) if a.ty != BOOL else INT))
        elif isinstance(a, Size):
            key.append(("size", a.poly))
        elif isinstance(a, Vec):
            key.append(("vec", a.which))
        elif isinstance(a, Offsets):
            key.append(("off", a.layout.name, a.which))
        elif isinstance(a, Array):
            key.append(("arr", a.length))
        elif a is None:
            key.append(("none",))
        else:
            key.append(("?", repr(a)))
    return tuple(key)


def _specialise(ctx: _FileContext, dispatcher: Any, args: list[Any], node: ast.AST, caller: Any) -> tuple[str, _Spec]:
    fn = dispatcher.py_func
    if fn in ctx.stack:
        caller.fail(node, f"a recursive call of {fn.__name__}")
    key = (fn, _spec_key(args))
    if key in ctx.specs:
        spec = ctx.specs[key][1]
        return spec.cname, spec
    base = c_identifier(fn.__name__, _where_prefix(fn))
    cname = base
    k = 2
    while cname in ctx.names:
        cname = f"{base}_{k}"
        k += 1
    ctx.names.add(cname)
    if len([1 for kk in ctx.specs if kk[0] is fn]) > 8:
        caller.fail(node, f"more than 8 specialisations of {fn.__name__}")
    bindings: list[Any] = []
    for a in args:
        if isinstance(a, Expr):
            bindings.append(Expr("", a.ty if a.ty != BOOL else BOOL))
        elif isinstance(a, Array):
            bindings.append(Array("", a.const, a.length))
        else:
            bindings.append(a)
    tr = _FunctionTranslator(ctx, fn, cname, bindings, top=False)
    ctx.stack.append(fn)
    code, cost = tr.run()
    ctx.stack.pop()
    ctx.emitted.append((cname, code))
    ctx.order.append(f"{fn.__module__}.{fn.__qualname__}")
    all_params: list[tuple[str | None, str]] = []
    types = {}
    names = [x.arg for x in tr.fdef.args.args]
    declared = {n for _, n in tr.params_c}
    for n, b in zip(names, bindings, strict=True):
        if n in declared:
            all_params.append(("decl", n))
            if isinstance(b, Expr):
                types[n] = REAL if b.ty == REAL else INT
        else:
            all_params.append((None, n))
    spec = _Spec(cname, cost, tr.returns, tr.written, all_params, types)
    ctx.specs[key] = (cname, spec)
    return cname, spec


def translate(
    kernel: Callable[..., Any],
    prefix: str,
    precision: str,
    params_layout: Layout,
    state_layout: Layout,
    dims: dict[str, int],
    sizes: dict[str, str],
    reads_ref: bool,
) -> Translation:
    """Translate ``kernel`` (a controller's ``@kernel`` step) and the helpers it calls into C99.

    Parameters
    ----------
    kernel : numba dispatcher
        ``f(params, state, t, dt, e, y, ym, ref, x, u)``.
    prefix : str
        C prefix of the controller (``rf_robust``): the struct types are ``<prefix>_params``/``_state``.
    precision : {"double", "float"}
        Float builds compensate the running sums of the state fields declared ``integral``.
    params_layout, state_layout : Layout
        The controller's declared layouts.
    dims : dict
        Value of every dimension (``m``, ``n``, the dimension fields).
    sizes : dict
        C macro of every dimension (``{"m": "RF_ROBUST_M", ...}``).
    reads_ref : bool
        Whether ``ref`` (3 N reals) is an input; when False a read of ``ref`` is refused.

    Raises
    ------
    InputError
        One line naming the construct outside the kernel subset and its source line.
    """
    fn = getattr(kernel, "py_func", None)
    if fn is None:
        raise InputError(f"{kernel!r} is not a compiled @kernel function")
    integral = frozenset(f.name for f in state_layout.fields if getattr(f, "integral", False))
    ctx = _FileContext(prefix, precision, params_layout, state_layout, sizes, dims, integral)
    m = Poly.sym(sizes["m"])
    nref = Poly.sym(sizes["n"]).scale(3) if "n" in sizes else None
    ctx.names |= {"rf_min", "rf_max", "rf_kadd", "rf_clip", "rf_imin", "rf_imax"}
    bindings = [
        Vec("params", "params"),
        Vec("state", "state"),
        None,  # t
        Expr("", REAL),  # dt
        Array("", True, m),  # e
        Array("", True, m),  # y
        Array("", True, m),  # ym
        Array("", True, nref) if reads_ref else None,  # ref
        None,  # x
        Array("", False, m),  # u
    ]
    base = c_identifier(fn.__name__, _where_prefix(fn))
    ctx.names.add(base)
    tr = _FunctionTranslator(ctx, fn, base, bindings, top=True)
    ctx.stack.append(fn)
    code, cost = tr.run()
    ctx.emitted.append((base, code))
    ctx.order.append(f"{fn.__module__}.{fn.__qualname__}")
    args = tuple(n for _, n in tr.params_c)
    int_fields = frozenset(k for k, only_int in ctx.int_reads.items() if only_int)
    return Translation(
        "\n".join(c for _, c in ctx.emitted),
        base,
        args,
        cost,
        int_fields,
        "ref" in tr.used,
        frozenset(ctx.helpers),
        tuple(ctx.order),
    )
