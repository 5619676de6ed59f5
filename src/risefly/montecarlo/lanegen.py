"""The batched engine's lanes, generated from a law's kernel: the law is written once.

A kernel ``step(params, state, t, dt, e, y, y_m, ref, x, u)`` steps one run. Its *lanes* step a
group of ``L`` runs laid out as a structure of arrays: every per-run array gains a last axis of
length ``L`` (``params[i]`` becomes ``params[i, ll]``), and the lane loop ``for ll in range(L)``
is innermost, so that LLVM turns it into SIMD vectors. :func:`lane_source` writes that function
from the kernel's syntax tree (:mod:`risefly.controllers.kernel_source`, whose subset it
accepts):

- every value is *uniform* (the same in all runs: sizes, loop counters, layout offsets, t, dt,
  the reference signals, and the fields a layout declares ``structure``, read from lane 0) or
  *per run*; a statement that computes a per-run value runs inside a lane loop, and consecutive
  such statements share one lane loop;
- loops over uniform ranges stay outside the lane loops; an ``if`` on a per-run condition runs
  per lane (a first-sample initialisation), one on a uniform condition is left to LLVM, which
  takes the test out of the lane loop;
- a per-run scalar that lives longer than one lane loop is kept in a row of a scratch array
  (``scr``, rows x L), or recomputed where it is read when it depends on parameters only;
- a call of another kernel with per-run arrays becomes a call of that kernel's lanes (generated
  the same way); a scalar kernel (``sign_of``, ``tanh_fast``) is called per lane as it is.

Each lane computes exactly the kernel's expressions in the kernel's order, so a batched run
equals its single run (to the last bits fast-math may move: tested within 1e-12).

**Where the code lives.** numba caches only functions defined in a file, so the generated source
is a file: ``lanes-<sha256 of its text>.py`` in the build's cache folder
(:func:`risefly.buildid.cache_dir`), written at first use and imported from there. Its name *is*
the hash of its content, so a file can never be stale: a changed kernel or generator gives
different text, hence another file (a file whose content does not match its name is written
again). Generated files are not committed because a user's own law (imported from the user's
package) must get lanes too, and one mechanism serves both; :func:`lane_source` shows the code.
"""

from __future__ import annotations

import ast
import copy
import hashlib
import importlib.util
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from risefly.controllers.kernel_source import (
    KernelSource,
    check_subset,
    index_layout,
    is_kernel,
    kernel_source,
)
from risefly.errors import InputError

#: Runs per structure-of-arrays group, the generated lane loops' constant trip count (the fastest of
#: 4, 8, 32 and 64 on the Osprey sweep: see the performance page).
LANES = 64

# value kinds
U, UA, IDX, VA, VS = "uniform", "uniform array", "offsets", "per-run array", "per-run scalar"
#: The top-level kernel's argument kinds (params, state, t, dt, e, y, y_m, ref, x, u).
KERNEL_KINDS = (VA, VA, U, U, VA, VA, UA, UA, VA, VA)
LANE = "ll"
SCRATCH = "scr"
WIDTH = "L"


@dataclass
class _Var:
    kind: str
    layout: Any = None  # an IDX's layout
    storage: str = "local"  # VS: "local", "row" (scratch row), "arg" (an (L,) array argument), "remat"
    row: int = -1
    remat: ast.expr | None = None
    is_int: bool = False


@dataclass
class _Block:
    """Consecutive per-run statements sharing one lane loop."""

    stmts: list[ast.stmt] = field(default_factory=list)


class _LaneWriter:
    """Writes the lanes of one kernel for one signature of argument kinds."""

    def __init__(self, gen: _Generator, ks: KernelSource, kinds: tuple, fname: str) -> None:
        self.gen, self.ks, self.fname = gen, ks, fname
        self.vars: dict[str, _Var] = {}
        for a, k in zip(ks.args, kinds, strict=True):
            if isinstance(k, tuple):  # (IDX, layout)
                self.vars[a] = _Var(IDX, layout=k[1])
            elif k == VS:
                self.vars[a] = _Var(VS, storage="arg")
            else:
                self.vars[a] = _Var(k)
        self.args = set(ks.args)
        self.body = self._normalise(copy.deepcopy(ks.tree.body))
        self.loop_targets: set[str] = set()
        self.assign_count: dict[str, int] = {}
        for node in ast.walk(ast.Module(body=self.body, type_ignores=[])):
            if isinstance(node, ast.For) and isinstance(node.target, ast.Name):
                self.loop_targets.add(node.target.id)
            if isinstance(node, (ast.Assign, ast.AugAssign)):
                t = node.targets[0] if isinstance(node, ast.Assign) else node.target
                if isinstance(t, ast.Name):
                    self.assign_count[t.id] = self.assign_count.get(t.id, 0) + 1
        self._infer()
        for node in ast.walk(ast.Module(body=self.body, type_ignores=[])):
            t = node.targets[0] if isinstance(node, ast.Assign) else getattr(node, "target", None)
            if isinstance(node, (ast.Assign, ast.AugAssign)) and isinstance(t, ast.Name) and t.id in self.args:
                if self.vars[t.id].kind == VS:  # it is the caller's scratch row here, not a copy
                    raise self._refuse(node, f"an assignment to the per-run argument {t.id!r} (assign a local)")
        self.mutable = self._mutable_bases()
        self.items = self._structure(self.body)
        self.rows = 0
        self._storage()
        self.calls: list[tuple[str, int]] = []

    # -- normalisation and kinds ----------------------------------------------------------------
    def _normalise(self, body: list[ast.stmt]) -> list[ast.stmt]:
        """Split ``a, b = x, y`` into two assignments; recurse into bodies."""
        out: list[ast.stmt] = []
        for s in body:
            if isinstance(s, ast.Assign) and isinstance(s.targets[0], ast.Tuple):
                tgt, val = s.targets[0], s.value
                if not isinstance(val, ast.Tuple) or len(val.elts) != len(tgt.elts):
                    raise self._refuse(s, "a tuple assignment from something other than a tuple of the same length")
                targets = {n.id for n in ast.walk(tgt) if isinstance(n, ast.Name)}
                if targets & {n.id for n in ast.walk(val) if isinstance(n, ast.Name)}:  # a, b = b, a
                    raise self._refuse(s, "a tuple assignment whose values read its targets")
                for t, v in zip(tgt.elts, val.elts, strict=True):
                    out.append(ast.copy_location(ast.Assign(targets=[t], value=v), s))
                continue
            for attr in ("body", "orelse"):
                if hasattr(s, attr):
                    setattr(s, attr, self._normalise(getattr(s, attr)))
            out.append(s)
        return out

    def _refuse(self, node: ast.AST, what: str) -> InputError:
        return InputError(f"kernel {self.ks.where(node)}: {what} cannot run across lanes; "
                          "rewrite it in the kernel subset")  # fmt: skip

    def kind(self, e: ast.expr) -> str:
        """The kind of an expression under the current variable kinds."""
        if isinstance(e, ast.Constant):
            return U
        if isinstance(e, ast.Name):
            v = self.vars.get(e.id)
            if v is not None:
                return v.kind
            return U  # a global: number, tuple, module, kernel
        if isinstance(e, ast.Attribute):
            return U  # x.shape, P.field, np.pi
        if isinstance(e, ast.Subscript):
            base = self.kind(e.value)
            if isinstance(e.value, ast.Attribute) and e.value.attr == "shape":
                return U
            if base == VA:
                if self._structural(e.slice):
                    return UA if isinstance(e.slice, ast.Slice) else U
                return VA if isinstance(e.slice, ast.Slice) else VS
            if base == UA:
                if isinstance(e.slice, ast.Slice):
                    return UA
                return VS if self.kind(e.slice) == VS else U
            if base == U:
                return U if self.kind(e.slice) != VS else VS
            raise self._refuse(e, f"indexing a {base}")
        if isinstance(e, ast.Call):
            obj = self._callee(e)
            if index_layout(obj) is not None:
                return IDX
            kinds = [self.kind(a) for a in e.args]
            if any(k == VA for k in kinds):
                raise self._refuse(e, "a call with per-run arrays inside an expression")
            return VS if VS in kinds else U
        if isinstance(e, ast.Slice):
            parts = [p for p in (e.lower, e.upper, e.step) if p is not None]
            return VS if any(self.kind(p) == VS for p in parts) else U
        kinds = [self.kind(c) for c in ast.iter_child_nodes(e) if isinstance(c, ast.expr)]
        if VA in kinds or UA in kinds:
            raise self._refuse(e, "arithmetic on whole arrays")
        return VS if VS in kinds else U

    def _structural(self, index: ast.expr) -> bool:
        """Whether an index addresses a structure field only (``P.rows + b``, ``P.rows : P.rows + nb``)."""
        fields = [n for n in ast.walk(index) if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)]
        offsets = [(n, self.vars.get(n.value.id)) for n in fields]
        offsets = [(n, v) for n, v in offsets if v is not None and v.kind == IDX]
        if not offsets:
            return False
        if any(v.layout is None or n.attr not in v.layout.structural() for n, v in offsets):
            return False
        names = [n for n in ast.walk(index) if isinstance(n, ast.Name)]
        return all(self.vars.get(n.id) is None or self.vars[n.id].kind in (U, IDX) for n in names)

    def _callee(self, call: ast.Call) -> Any:
        f = call.func
        return self.ks.resolve(f.id) if isinstance(f, ast.Name) else None

    def _infer(self) -> None:
        """Kinds of the local names, to a fixed point (a name per-run anywhere is per-run everywhere)."""
        for _ in range(50):
            changed = False
            # an assignment under a per-run condition makes a per-run value, whatever it assigns
            controlled = {id(n) for s in ast.walk(ast.Module(body=self.body, type_ignores=[]))
                          if isinstance(s, ast.If) and self._kind_or_uniform(s.test) == VS
                          for n in ast.walk(s) if isinstance(n, (ast.Assign, ast.AugAssign))}  # fmt: skip
            for node in ast.walk(ast.Module(body=self.body, type_ignores=[])):
                if isinstance(node, ast.For) and isinstance(node.target, ast.Name):
                    if node.target.id not in self.vars:
                        self.vars[node.target.id] = _Var(U)
                        changed = True
                    continue
                if not isinstance(node, (ast.Assign, ast.AugAssign)):
                    continue
                t = node.targets[0] if isinstance(node, ast.Assign) else node.target
                if not isinstance(t, ast.Name):
                    continue
                k = self.kind(node.value)
                if isinstance(node, ast.AugAssign) and t.id in self.vars and self.vars[t.id].kind == VS:
                    k = VS
                if id(node) in controlled:
                    if k not in (U, VS):
                        raise self._refuse(node, f"{t.id!r}, a {k}, assigned under a per-run condition")
                    k = VS
                old = self.vars.get(t.id)
                layout = self._layout_of(node.value) if k == IDX else None
                if old is None:
                    self.vars[t.id] = _Var(k, layout=layout)
                    changed = True
                elif old.kind != k:
                    if {old.kind, k} == {U, VS}:
                        if old.kind != VS:
                            old.kind = VS
                            changed = True
                    else:
                        raise self._refuse(node, f"{t.id!r} being both a {old.kind} and a {k}")
            if not changed:
                break
        for name, v in self.vars.items():
            if v.kind == VS and name not in self.args:
                v.is_int = self._is_int(name)

    def _kind_or_uniform(self, e: ast.expr) -> str:
        """:meth:`kind`, with the names not yet inferred taken as uniform (during inference)."""
        try:
            return self.kind(e)
        except InputError:
            return U

    def _layout_of(self, call: ast.expr) -> Any:
        return index_layout(self._callee(call)) if isinstance(call, ast.Call) else None

    def _is_int(self, name: str) -> bool:
        for node in ast.walk(ast.Module(body=self.body, type_ignores=[])):
            if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name) and node.targets[0].id == name:
                v = node.value
                return isinstance(v, ast.Call) and isinstance(v.func, ast.Name) and v.func.id == "int"
        return False

    def _mutable_bases(self) -> set[str]:
        """Per-run arrays written here or passed to another kernel (and the arrays they view)."""
        base: dict[str, str] = {}
        for node in ast.walk(ast.Module(body=self.body, type_ignores=[])):
            if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name):
                v = node.value
                if isinstance(v, ast.Subscript) and isinstance(v.value, ast.Name) and isinstance(v.slice, ast.Slice):
                    base[node.targets[0].id] = v.value.id

        out: set[str] = set()
        for node in ast.walk(ast.Module(body=self.body, type_ignores=[])):
            t = None
            if isinstance(node, ast.Assign):
                t = node.targets[0]
            elif isinstance(node, ast.AugAssign):
                t = node.target
            if isinstance(t, ast.Subscript) and isinstance(t.value, ast.Name):
                out.add(_root(base, t.value.id))
            if isinstance(node, ast.Call) and is_kernel(self._callee(node)):
                for a in node.args:
                    for n in ast.walk(a):
                        if isinstance(n, ast.Name) and self.vars.get(n.id, _Var(U)).kind == VA:
                            out.add(_root(base, n.id))
        self._base = base
        return {n for n in self.vars if self.vars[n].kind == VA and _root(base, n) in out}

    # -- structure: group statements and lane blocks --------------------------------------------
    def _is_procedure_call(self, s: ast.stmt) -> bool:
        return isinstance(s, ast.Expr) and isinstance(s.value, ast.Call) and is_kernel(self._callee(s.value))

    def _has_procedure_call(self, s: ast.stmt) -> bool:
        return any(self._is_procedure_call(n) for n in ast.walk(s) if isinstance(n, ast.stmt))

    def _structure(self, body: list[ast.stmt]) -> list[Any]:
        items: list[Any] = []

        def lane(s: ast.stmt) -> None:
            if items and isinstance(items[-1], _Block):
                items[-1].stmts.append(s)
            else:
                items.append(_Block([s]))

        for s in body:
            if isinstance(s, ast.Pass):
                continue
            if isinstance(s, ast.Return):
                if s.value is not None:
                    raise self._refuse(s, "a kernel with per-run arrays that returns a value")
                continue
            if isinstance(s, (ast.Assign, ast.AugAssign)):
                t = s.targets[0] if isinstance(s, ast.Assign) else s.target
                if isinstance(t, ast.Name):
                    k = self.vars[t.id].kind
                    (lane(s) if k == VS else items.append(s))
                elif isinstance(t, ast.Subscript) and self.kind(t.value) == VA:
                    lane(s)
                else:
                    raise self._refuse(s, "a write into an array that is not per run")
            elif isinstance(s, ast.For):
                if isinstance(s.iter, ast.Call) and any(self.kind(a) == VS for a in s.iter.args):
                    raise self._refuse(s, "a loop whose range differs between runs")
                s.body = self._structure(s.body)
                items.append(s)
            elif isinstance(s, ast.If):
                if self._has_procedure_call(s):
                    if self.kind(s.test) == VS:
                        raise self._refuse(s, "a call of a kernel under a per-run condition")
                    s.body = self._structure(s.body)
                    s.orelse = self._structure(s.orelse)
                    items.append(s)
                else:
                    lane(s)  # per lane; a uniform test LLVM takes out of the lane loop
            elif self._is_procedure_call(s):
                items.append(s)
            else:
                raise self._refuse(s, f"the statement {ast.unparse(s)!r}")
        return items

    # -- storage of per-run scalars ---------------------------------------------------------------
    def _storage(self) -> None:
        where: dict[str, set[int]] = {}
        local_ok: dict[str, bool] = {}
        group_use: set[str] = set()

        def visit(items: list[Any]) -> None:
            for it in items:
                if isinstance(it, _Block):
                    for s in it.stmts:
                        for name, _ in _references(s):
                            if self.vars.get(name, _Var(U)).kind != VS:
                                continue
                            where.setdefault(name, set()).add(id(it))
                            local_ok.setdefault(name, _defined_before_use(it.stmts, name))
                elif isinstance(it, ast.For):
                    visit(it.body)
                elif isinstance(it, ast.If):
                    group_use.update(n for n, _ in _references_expr(it.test))
                    visit(it.body)
                    visit(it.orelse)
                else:
                    group_use.update(n for n, _ in _references(it))

        visit(self.items)
        for name, v in self.vars.items():
            if v.kind != VS or v.storage == "arg":
                continue
            blocks = where.get(name, set())
            if len(blocks) <= 1 and name not in group_use and local_ok.get(name, False):
                v.storage = "local"
            elif name not in group_use and self._rematerialisable(name):  # a kernel's argument needs a row
                v.storage = "remat"
            else:
                v.storage, v.row = "row", self.rows
                self.rows += 1

    def _rematerialisable(self, name: str) -> bool:
        if self.assign_count.get(name, 0) != 1 or name in self.loop_targets:
            return False
        for node in ast.walk(ast.Module(body=self.body, type_ignores=[])):
            if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name) and node.targets[0].id == name:
                value = node.value
                break
        else:
            return False
        for n in ast.walk(value):
            if isinstance(n, ast.Name):
                v = self.vars.get(n.id)
                if v is None:
                    continue
                if v.kind == VS or n.id in self.loop_targets or self.assign_count.get(n.id, 0) > 1:
                    return False
                if v.kind == VA and (n.id in self.mutable or _root(self._base, n.id) in self.mutable):
                    return False
        self.vars[name].remat = value
        return True

    # -- emission -------------------------------------------------------------------------------
    def uniform_expr(self, e: ast.expr) -> ast.expr:
        """``e`` as the group computes it once (structure fields and offsets from lane 0)."""
        return _LaneRewrite(self, lane=False).visit(copy.deepcopy(e))

    def emit(self) -> list[str]:
        args = ", ".join([*self.ks.args, SCRATCH, WIDTH])
        lines = [f"@lane\ndef {self.fname}({args}):"]
        lines += self._emit_items(self.items, 1)
        if len(lines) == 1:
            lines.append("    pass")
        return lines

    def _emit_items(self, items: list[Any], depth: int) -> list[str]:
        pad = "    " * depth
        out: list[str] = []
        for it in items:
            if isinstance(it, _Block):
                stmts = [s for s in it.stmts if not self._remat_definition(s)]
                if stmts:
                    out.append(f"{pad}for {LANE} in range({WIDTH}):")
                for s in stmts:
                    out += _indent(ast.unparse(self._lane_stmt(s)), depth + 1)
            elif isinstance(it, ast.For):
                out.append(f"{pad}for {ast.unparse(it.target)} in {ast.unparse(self.uniform_expr(it.iter))}:")
                out += self._emit_items(it.body, depth + 1) or [f"{pad}    pass"]
            elif isinstance(it, ast.If):
                out.append(f"{pad}if {ast.unparse(self.uniform_expr(it.test))}:")
                out += self._emit_items(it.body, depth + 1) or [f"{pad}    pass"]
                if it.orelse:
                    out.append(f"{pad}else:")
                    out += self._emit_items(it.orelse, depth + 1)
            elif self._is_procedure_call(it):
                out.append(pad + self._call(it.value))
            else:
                t = it.targets[0] if isinstance(it, ast.Assign) else it.target
                op = "=" if isinstance(it, ast.Assign) else f"{_OPS[type(it.op)]}="
                out.append(f"{pad}{ast.unparse(t)} {op} {ast.unparse(self.uniform_expr(it.value))}")
        return out

    def _remat_definition(self, s: ast.stmt) -> bool:
        """The assignment of a scalar that is recomputed where it is read (it is not emitted)."""
        if not (isinstance(s, ast.Assign) and isinstance(s.targets[0], ast.Name)):
            return False
        v = self.vars.get(s.targets[0].id)
        return v is not None and v.storage == "remat"

    def _lane_stmt(self, s: ast.stmt) -> ast.stmt:
        s = copy.deepcopy(s)
        return _LaneRewrite(self, lane=True).visit(s)

    def _call(self, call: ast.Call) -> str:
        callee = self._callee(call)
        sub = kernel_source(callee)
        kinds: list[Any] = []
        args: list[str] = []
        for a in call.args:
            k = self.kind(a)
            if k == IDX:
                v = self.vars.get(a.id) if isinstance(a, ast.Name) else None
                kinds.append((IDX, v.layout if v else self._layout_of(a)))
                args.append(ast.unparse(self.uniform_expr(a)))
            elif k == VS:
                v = self.vars.get(a.id) if isinstance(a, ast.Name) else None
                if v is None or v.storage not in ("row", "arg"):
                    raise self._refuse(call, "a per-run scalar expression passed to a kernel (name it first)")
                kinds.append(VS)
                args.append(f"{SCRATCH}[{v.row}]" if v.storage == "row" else a.id)
            else:
                kinds.append(k)
                args.append(ast.unparse(self.uniform_expr(a)) if k != VA else ast.unparse(a))
        name, rows = self.gen.function(sub, tuple(kinds))
        self.calls.append((name, rows))
        return f"{name}({', '.join(args)}, {SCRATCH}[{self.rows}:], {WIDTH})"

    def total_rows(self) -> int:
        return self.rows + max((r for _, r in self.calls), default=0)


_OPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//", ast.Mod: "%", ast.Pow: "**",
        ast.BitAnd: "&", ast.BitOr: "|", ast.BitXor: "^", ast.LShift: "<<", ast.RShift: ">>"}  # fmt: skip


class _LaneRewrite(ast.NodeTransformer):
    """Rewrites names and subscripts for one lane (``lane``) or for the whole group."""

    def __init__(self, w: _LaneWriter, lane: bool) -> None:
        self.w, self.lane = w, lane

    def visit_Name(self, node: ast.Name) -> ast.expr:
        v = self.w.vars.get(node.id)
        if v is None or v.kind != VS or not self.lane:
            return node
        if v.storage == "local":
            return node
        if v.storage == "remat" and isinstance(node.ctx, ast.Load):
            return self.visit(copy.deepcopy(v.remat))
        if v.storage == "remat":
            raise self.w._refuse(node, f"a second assignment of {node.id!r}")
        if v.storage == "row":
            index: ast.expr = ast.Tuple(elts=[_const(v.row), _name(LANE)], ctx=ast.Load())
            out: ast.expr = ast.Subscript(value=_name(SCRATCH), slice=index, ctx=node.ctx)
        else:
            out = ast.Subscript(value=_name(node.id), slice=_name(LANE), ctx=node.ctx)
        if v.is_int and isinstance(node.ctx, ast.Load):
            out = ast.Call(func=_name("int"), args=[out], keywords=[])
        return out

    def visit_Call(self, node: ast.Call) -> ast.expr:
        obj = self.w._callee(node)
        if index_layout(obj) is not None:  # offsets from lane 0: the layout's dimensions are structure
            first = node.args[0]
            node.args = [_sub_tuple(first, ast.Slice(), _const(0)), *[self.visit(a) for a in node.args[1:]]]
            return node
        self.generic_visit(node)
        return node

    def visit_Subscript(self, node: ast.Subscript) -> ast.expr:
        base = node.value
        if isinstance(base, ast.Attribute) and base.attr == "shape":
            return node
        k = self.w.kind(base)
        if k == VA:
            structural = self.w._structural(node.slice)
            idx = self.visit(node.slice) if not structural else node.slice
            node.value = self.visit(base)
            if structural:
                node.slice = ast.Tuple(elts=[idx, _const(0)], ctx=ast.Load())
            elif isinstance(node.slice, ast.Slice):
                node.slice = idx  # a view of rows: (rows, L)
            elif self.lane:
                node.slice = ast.Tuple(elts=[idx, _name(LANE)], ctx=ast.Load())
            else:
                raise self.w._refuse(node, "a per-run value read outside a lane loop")
            return node
        self.generic_visit(node)
        return node


def _name(s: str) -> ast.Name:
    return ast.Name(id=s, ctx=ast.Load())


def _const(v: Any) -> ast.Constant:
    return ast.Constant(value=v)


def _sub_tuple(value: ast.expr, *index: ast.expr) -> ast.Subscript:
    return ast.Subscript(value=value, slice=ast.Tuple(elts=list(index), ctx=ast.Load()), ctx=ast.Load())


def _root(base: dict[str, str], n: str) -> str:
    while n in base:
        n = base[n]
    return n


def _indent(text: str, depth: int) -> list[str]:
    return ["    " * depth + line for line in text.splitlines()]


def _references_expr(e: ast.AST) -> list[tuple[str, bool]]:
    return [(n.id, isinstance(n.ctx, ast.Store)) for n in ast.walk(e) if isinstance(n, ast.Name)]


def _references(s: ast.stmt) -> list[tuple[str, bool]]:
    """(name, is_store) in execution order: an assignment's value before its target."""
    if isinstance(s, ast.Assign):
        return _references_expr(s.value) + _references_expr(s.targets[0])
    if isinstance(s, ast.AugAssign):
        t = s.target
        loads = [(t.id, False)] if isinstance(t, ast.Name) else []
        return loads + _references_expr(s.value) + _references_expr(t)
    if isinstance(s, (ast.If, ast.For)):
        head = s.test if isinstance(s, ast.If) else s.iter
        out = _references_expr(head)
        for b in [*s.body, *s.orelse]:
            out += _references(b)
        return out
    return _references_expr(s)


def _names(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


def _assigns(s: ast.stmt, name: str) -> bool:
    """A plain assignment of ``name`` whose value does not read it."""
    return (isinstance(s, ast.Assign) and isinstance(s.targets[0], ast.Name) and s.targets[0].id == name
            and name not in _names(s.value))  # fmt: skip


def _defines(stmts: list[ast.stmt], name: str) -> bool:
    """Whether every path through ``stmts`` assigns ``name`` before it reads it."""
    for s in stmts:
        if name not in _names(s):
            continue
        if _assigns(s, name):
            return True
        return (isinstance(s, ast.If) and name not in _names(s.test) and _defines(s.body, name)
                and _defines(s.orelse, name))  # fmt: skip
    return False


def _defined_before_use(stmts: list[ast.stmt], name: str) -> bool:
    """Whether a lane loop over ``stmts`` may keep ``name`` as a plain local.

    True when no read sees a value from another lane: every read follows an assignment on its own
    path, in the same lane iteration.
    """
    refs = [s for s in stmts if name in _names(s)]
    if not refs or _defines(stmts, name):
        return True
    first = refs[0]
    if len(refs) == 1 and isinstance(first, ast.If) and name not in _names(first.test):
        return _defined_before_use(first.body, name) and _defined_before_use(first.orelse, name)
    return False


class _Generator:
    """Collects the lane functions of one generated module (a law and the kernels it calls)."""

    def __init__(self) -> None:
        self.functions: dict[tuple, tuple[str, int]] = {}
        self.code: list[list[str]] = []
        self.imports: dict[str, tuple[str, Any]] = {}
        self.taken: set[str] = set()

    def function(self, ks: KernelSource, kinds: tuple) -> tuple[str, int]:
        """The name and scratch rows of the lanes of ``ks`` for ``kinds`` (written on first request)."""
        key = (ks.module, ks.name, tuple(k if not isinstance(k, tuple) else (k[0], k[1].name) for k in kinds))
        if key in self.functions:
            return self.functions[key]
        check_subset(ks)
        base = f"{ks.name}_lanes"
        name, i = base, 1
        while name in self.taken:
            i += 1
            name = f"{base}_{i}"
        self.taken.add(name)
        w = _LaneWriter(self, ks, kinds, name)
        lines = w.emit()  # generates its callees first (they are appended before it)
        for node in ast.walk(ks.tree):
            if isinstance(node, ast.Name) and node.id not in w.vars and node.id in ks.globals:
                obj = ks.globals[node.id]
                known = self.imports.setdefault(node.id, (ks.module, obj))
                if known[1] is not obj:
                    raise InputError(f"kernel {ks.name}: the name {node.id!r} means another object in {known[0]}; "
                                     "rename one of them")  # fmt: skip
        self.functions[key] = (name, w.total_rows())
        self.code.append(lines)
        return self.functions[key]

    def module_text(self, header: str, extra: list[str]) -> str:
        lines = [f'"""{header}"""', "", "# generated by risefly.montecarlo.lanegen: do not edit", ""]
        lines.append("from risefly.jit import kernel, lane, wide_vectors")
        for name, (mod, obj) in sorted(self.imports.items()):
            if obj is np:
                lines.append(f"import numpy as {name}")
            elif obj is math:
                lines.append(f"import math as {name}")
            else:
                lines.append(f"from {mod} import {name}")
        for fn in self.code:
            lines += ["", ""] + fn
        lines += extra
        return "\n".join(lines) + "\n"


# -- the modules ---------------------------------------------------------------------------------
def _law_module(cls: Any, width: int) -> tuple[str, str, int]:
    """(source, entry, scratch rows) of the module holding the lanes of controller class ``cls``.

    The entry ``lanes_<name>`` is a kernel with the lane count (``width``) a constant, so its lane
    loops are whole SIMD vectors (as wide as the machine has, :func:`risefly.jit.wide_vectors`,
    unless the law's ``wide_lanes`` is false); the kernels it calls are inlined into it, and it into
    the batched loop (a call of its own cost the loop's reference counting of its ten array
    arguments per sample: 7 % of a robust Osprey batch, measured).
    """
    gen = _Generator()
    name, rows = gen.function(kernel_source(cls.kernel), KERNEL_KINDS)
    args = "params, state, t, dt, e, y, ym, ref, x, u, scr"
    entry = f"lanes_{cls.name}"
    wide = ["    wide_vectors()"] if cls.wide_lanes else []
    extra = ["", "", "@kernel", f"def {entry}({args}):", *wide, f"    {name}({args}, {int(width)})"]
    return gen.module_text(f"Lanes of {cls.name}, derived from its kernel ({width} lanes).", extra), entry, rows


@dataclass(frozen=True)
class LaneModule:
    """A generated module of lanes: its source, file, imported module, entry name and scratch rows."""

    source: str
    path: Path
    module: Any
    entry: str
    rows: int

    @property
    def function(self) -> Any:
        """The entry kernel ``lanes_<name>(params, state, t, dt, e, y, ym, ref, x, u, scr)``, for compiled code."""
        return getattr(self.module, self.entry)

    @property
    def scratch_rows(self) -> int:
        """Rows of the scratch array the lanes need (at least 1)."""
        return max(1, self.rows)


_LOADED: dict[str, LaneModule] = {}
_BY_CLASS: dict[Any, LaneModule] = {}


def lane_source(controller: Any) -> str:
    """The generated lanes of a controller class (or instance) as Python source, to read."""
    cls = controller if isinstance(controller, type) else type(controller)
    return _law_module(cls, LANES)[0]


def lanes_for(cls: Any) -> LaneModule:
    """The :class:`LaneModule` of controller class ``cls``: generated, written to the build's cache folder, imported.

    Raises
    ------
    InputError
        When its kernel is outside the subset, or the cache folder cannot be written.
    """
    known = _BY_CLASS.get(cls)
    if known is not None:  # every chunk of a sweep asks: the syntax tree is walked once per process
        return known
    source, entry, rows = _law_module(cls, LANES)
    digest = hashlib.sha256(source.encode()).hexdigest()[:20]
    known = _LOADED.get(digest)
    if known is not None:
        _BY_CLASS[cls] = known
        return known
    from risefly.buildid import cache_dir

    folder = cache_dir() / "lanes"
    path = folder / f"lanes_{digest}.py"
    try:
        current = path.read_text(encoding="utf-8") if path.exists() else None
        if current != source:  # absent, or not what its name says (an interrupted or edited write)
            folder.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(source, encoding="utf-8")
            os.replace(tmp, path)
    except OSError as exc:
        raise InputError(f"cannot write the batched lanes to {folder} ({exc.strerror}); set NUMBA_CACHE_DIR to a "
                         "writable folder") from None  # fmt: skip
    name = f"risefly_lanes_{digest}"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    out = _LOADED[digest] = _BY_CLASS[cls] = LaneModule(source, path, module, entry, rows)
    return out
