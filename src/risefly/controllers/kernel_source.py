"""A control law's kernel as source: its syntax tree, the names it calls, and the subset it may use.

A kernel (:data:`risefly.jit.kernel`) is the one definition of a law; the batched engine's lanes
(:mod:`risefly.montecarlo.lanegen`) and the exported C are derived from its syntax tree. So a
kernel is written in a small subset of Python, the style risefly's own laws use:

- statements: assignments (one target, or a tuple of names from a tuple), augmented
  assignments, ``for`` over ``range(...)`` or over a module-level tuple of constants, ``if``,
  calls of other kernels as statements, ``return`` (helpers), ``pass``;
- expressions: arithmetic, comparisons, ``and``/``or``/``not``, ``a if c else b``, numbers,
  subscripts and slices of the kernel's arrays, ``x.shape[k]``, the offsets of a layout
  (``P.K``, from an index function :meth:`risefly.controllers.layout.Layout.index_function`),
  calls of ``min``, ``max``, ``abs``, ``int``, ``float``, ``range``, of ``math``/NumPy scalar
  functions and of other kernels.

:func:`check_subset` refuses anything else in one line that names the construct and where it is.
"""

from __future__ import annotations

import ast
import inspect
import math
import os
import textwrap
from dataclasses import dataclass
from typing import Any

import numpy as np

from risefly.errors import InputError

#: Python builtins a kernel may call.
BUILTINS = frozenset({"min", "max", "abs", "int", "float", "range"})
#: NumPy and math scalar functions a kernel may call (``np.NAME`` / ``math.NAME``), and constants.
SCALAR_FUNCTIONS = frozenset(
    {"tanh", "sin", "cos", "tan", "exp", "log", "sqrt", "floor", "ceil", "fabs", "arctan2", "atan2", "arctan",
     "atan", "abs", "sinh", "cosh", "fmin", "fmax", "rint", "hypot", "copysign", "expm1", "log1p"}
)  # fmt: skip
CONSTANTS = frozenset({"pi", "e", "inf"})

_STATEMENTS = (ast.Assign, ast.AugAssign, ast.For, ast.If, ast.Expr, ast.Return, ast.Pass)
_EXPRESSIONS = (
    ast.BinOp, ast.UnaryOp, ast.BoolOp, ast.Compare, ast.IfExp, ast.Call, ast.Name, ast.Constant,
    ast.Attribute, ast.Subscript, ast.Slice, ast.Tuple, ast.Load, ast.Store,
    ast.Add, ast.Sub, ast.Mult, ast.Div, ast.FloorDiv, ast.Mod, ast.Pow, ast.USub, ast.UAdd, ast.Not,
    ast.And, ast.Or, ast.Eq, ast.NotEq, ast.Lt, ast.LtE, ast.Gt, ast.GtE,
    ast.BitAnd, ast.BitOr, ast.BitXor, ast.LShift, ast.RShift, ast.Invert,
)  # fmt: skip


@dataclass
class KernelSource:
    """The syntax tree of one kernel and where it comes from.

    Attributes
    ----------
    function : Any
        The compiled kernel (a numba dispatcher).
    tree : ast.FunctionDef
        Its definition, docstring removed.
    globals : dict
        The module namespace its names resolve in.
    module, filename : str
        Its module and file; ``first_line`` the line of ``def`` in that file.
    """

    function: Any
    tree: ast.FunctionDef
    globals: dict[str, Any]
    module: str
    filename: str
    first_line: int

    @property
    def name(self) -> str:
        """The kernel's function name."""
        return self.tree.name

    @property
    def args(self) -> list[str]:
        """Its argument names."""
        return [a.arg for a in self.tree.args.args]

    def where(self, node: ast.AST) -> str:
        """``file:line`` of a node of the tree (the file's base name)."""
        return f"{os.path.basename(self.filename)}:{self.first_line + getattr(node, 'lineno', 1) - 1}"

    def resolve(self, name: str) -> Any:
        """The module-level object ``name`` refers to (None when it is not a global)."""
        return self.globals.get(name)


def kernel_source(function: Any) -> KernelSource:
    """The :class:`KernelSource` of a compiled kernel (or of a plain Python function).

    Raises
    ------
    InputError
        When its source cannot be read (a kernel typed at a prompt, or built by ``exec``).
    """
    py = getattr(function, "py_func", function)
    try:
        lines, first = inspect.getsourcelines(py)
    except (OSError, TypeError):
        raise InputError(f"kernel {getattr(py, '__qualname__', py)!r}: its source cannot be read; define it in a "
                         "module file") from None  # fmt: skip
    tree = ast.parse(textwrap.dedent("".join(lines)))
    fn = tree.body[0]
    if not isinstance(fn, ast.FunctionDef):
        raise InputError(f"kernel {py.__qualname__}: not a plain function definition")
    if fn.body and isinstance(fn.body[0], ast.Expr) and isinstance(fn.body[0].value, ast.Constant):
        fn.body = fn.body[1:] or [ast.Pass()]
    fn.decorator_list = []
    return KernelSource(function, fn, py.__globals__, py.__module__, inspect.getsourcefile(py) or "?", first)


def is_kernel(obj: Any) -> bool:
    """Whether ``obj`` is a compiled kernel helper (:data:`risefly.jit.kernel`)."""
    return hasattr(obj, "py_func") and bool(getattr(obj, "targetoptions", {}).get("forceinline"))


def index_layout(obj: Any) -> Any:
    """The :class:`~risefly.controllers.layout.Layout` whose index function ``obj`` is (None otherwise)."""
    return getattr(getattr(obj, "py_func", None), "risefly_layout", None)


def _refuse(ks: KernelSource, node: ast.AST, what: str) -> InputError:
    return InputError(f"kernel {ks.where(node)}: {what} is not in the kernel subset (loops over "
                      "range, arithmetic, comparisons, math/NumPy scalar functions, calls of other kernels, "
                      "layout fields); rewrite it in that style")  # fmt: skip


def check_subset(ks: KernelSource) -> None:
    """Refuse, in one line naming the construct and its line, anything outside the kernel subset."""
    fn = ks.tree
    if fn.args.vararg or fn.args.kwarg or fn.args.kwonlyargs or fn.args.defaults or fn.args.posonlyargs:
        raise _refuse(ks, fn, "a default, *args or keyword-only argument")
    assigned = {n.id for n in ast.walk(fn) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
    for node in (n for stmt in fn.body for n in ast.walk(stmt)):
        if isinstance(node, ast.stmt):
            if not isinstance(node, _STATEMENTS):
                raise _refuse(ks, node, f"'{type(node).__name__.lower()}'")
            if isinstance(node, ast.Assign) and len(node.targets) != 1:
                raise _refuse(ks, node, "a chained assignment")
            if isinstance(node, ast.For):
                _check_loop(ks, node)
            if isinstance(node, ast.For) and node.orelse:
                raise _refuse(ks, node, "a for ... else")
            continue
        if isinstance(node, ast.expr_context | ast.operator | ast.unaryop | ast.boolop | ast.cmpop):
            if not isinstance(node, _EXPRESSIONS):
                raise _refuse(ks, node, f"the operator {type(node).__name__}")
            continue
        if not isinstance(node, _EXPRESSIONS):
            raise _refuse(ks, node, f"a {type(node).__name__} expression")
        if isinstance(node, ast.Constant) and not isinstance(node.value, (int, float, bool)):
            raise _refuse(ks, node, f"the constant {node.value!r}")
        if isinstance(node, ast.Call):
            _check_call(ks, node)
        if isinstance(node, ast.Attribute):
            _check_attribute(ks, node)
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load):
            _check_name(ks, node, assigned)


def _check_loop(ks: KernelSource, node: ast.For) -> None:
    it = node.iter
    if isinstance(it, ast.Call) and isinstance(it.func, ast.Name) and it.func.id == "range":
        if not isinstance(node.target, ast.Name):
            raise _refuse(ks, node, "a for over range with a tuple target")
        return
    if isinstance(it, ast.Name) and isinstance(ks.resolve(it.id), tuple):
        return
    raise _refuse(ks, node, "a for over something other than range(...) or a module-level tuple")


def _check_call(ks: KernelSource, node: ast.Call) -> None:
    if node.keywords:
        raise _refuse(ks, node, "a keyword argument")
    f = node.func
    if isinstance(f, ast.Name):
        if f.id in BUILTINS:
            return
        obj = ks.resolve(f.id)
        if is_kernel(obj) or index_layout(obj) is not None:
            return
        raise _refuse(ks, node, f"a call of {f.id!r} (not a kernel, a layout's index function or an allowed builtin)")
    if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
        mod = ks.resolve(f.value.id)
        if mod in (np, math) and f.attr in SCALAR_FUNCTIONS:
            return
    raise _refuse(ks, node, f"the call {ast.unparse(f)}(...)")


def _check_attribute(ks: KernelSource, node: ast.Attribute) -> None:
    if isinstance(node.value, ast.Name) and ks.resolve(node.value.id) in (np, math):
        if node.attr in SCALAR_FUNCTIONS or node.attr in CONSTANTS:
            return
        raise _refuse(ks, node, f"{node.value.id}.{node.attr}")
    if node.attr == "shape" or isinstance(node.value, ast.Name):
        return  # x.shape, or a layout offset P.K (its name is checked where the offsets come from)
    raise _refuse(ks, node, f"the attribute {ast.unparse(node)}")


def _check_name(ks: KernelSource, node: ast.Name, assigned: set[str]) -> None:
    if node.id in assigned or node.id in ks.args or node.id in BUILTINS:
        return
    obj = ks.resolve(node.id)
    if obj is None and node.id not in ks.globals:
        raise _refuse(ks, node, f"the undefined name {node.id!r}")
    if obj in (np, math) or is_kernel(obj) or index_layout(obj) is not None:
        return
    if isinstance(obj, (int, float)) or (isinstance(obj, tuple) and _constant_tuple(obj)):
        return
    raise _refuse(ks, node, f"the global {node.id!r} (a {type(obj).__name__}; only numbers and tuples of numbers)")


def _constant_tuple(value: tuple) -> bool:
    return all(isinstance(v, (int, float)) or (isinstance(v, tuple) and _constant_tuple(v)) for v in value)
