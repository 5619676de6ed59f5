"""Declared layouts of the controllers' parameter and state vectors: the one place fields are named.

A controller's compiled kernel reads one flat float64 parameter vector and one flat state vector
(so that every controller fits the same kernel signature, the engine's single work buffer and a
batch of runs as rows of a matrix). A :class:`Layout` names the fields of such a vector in order
and sizes each by an integer expression in the layout's dimensions (``"m"``, ``"m*n"``,
``"nb*(m+npairs)"``). Everything else is derived from it:

- :meth:`Layout.pack` builds the vector from named values (``Controller.params``);
- :meth:`Layout.unpack` gives named views (Python accessors, the flight anti-windup, tests);
- :meth:`Layout.index_function` generates a compiled, always-inlined helper that returns a
  NamedTuple of where each field starts, so a kernel reads ``params[P.K + i]`` instead of
  ``params[2 + m + i]``; the vectors stay in the engine's one work buffer (its 4K-aliasing fix
  holds), and a pass that must vectorise takes a view of its field (``learning_feedforward``);
- the C generator and the batched engine read the same names and size expressions.

A *dimension field* (``dim=True``) is a scalar that stores a size read by later fields (the
number of regressor pairs, of learning blocks): the kernel reads it from the vector, so one
compiled kernel serves every plant. Other dimensions (``m``, ``n``) are arguments of the views
helper. In :meth:`Layout.unpack` a dimension field comes back as an int, other scalar fields of
a parameter layout as values, and in a state layout every other field is a view (a scalar one of
length 1).
"""

from __future__ import annotations

import ast
import collections
import keyword
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

_ALLOWED = (ast.Expression, ast.BinOp, ast.Name, ast.Load, ast.Constant, ast.Add, ast.Sub, ast.Mult, ast.FloorDiv)


@dataclass(frozen=True)
class Field:
    """One named field of a controller vector.

    Parameters
    ----------
    name : str
        Python identifier; also the C struct member name.
    size : str
        Integer expression in dimension names (``+ - * //``, integer constants), e.g. ``"m*n"``.
    doc : str
        What the field holds (with its equation number).
    dim : bool
        A scalar holding the dimension ``name`` that later sizes may use.
    structure : bool
        The same in every run of a batch (a mode, the plant's structure: rows, pairs); the batched
        engine reads it once per group of runs (:mod:`risefly.montecarlo.lanegen`) and refuses a
        batch whose runs differ in it. Dimension fields are structure too.
    integral : bool
        A running sum of the state (a forward-Euler integral, an accumulated update): the C
        export's float build keeps it as a compensated (Kahan) sum (:mod:`risefly.export.translate`).
    """

    name: str
    size: str = "1"
    doc: str = ""
    dim: bool = False
    structure: bool = False
    integral: bool = False

    def names(self) -> list[str]:
        """Dimension names the size expression uses."""
        tree = ast.parse(self.size, mode="eval")
        for node in ast.walk(tree):
            if not isinstance(node, _ALLOWED) or (isinstance(node, ast.Constant) and type(node.value) is not int):
                raise ValueError(f"field {self.name}: size {self.size!r} is not an integer expression of dimensions")
        return [node.id for node in ast.walk(tree) if isinstance(node, ast.Name)]


class Layout:
    """An ordered list of :class:`Field` s: one flat float64 vector of a controller.

    Parameters
    ----------
    name : str
        Identifier of the layout (the NamedTuple's type name).
    fields : sequence of Field
    mutable : bool
        True for a state layout (every field a view, written by the kernel).
    """

    def __init__(self, name: str, fields: list[Field] | tuple[Field, ...], *, mutable: bool) -> None:
        self.name = name
        self.fields = tuple(fields)
        self.mutable = mutable
        seen: set[str] = set()
        defined: set[str] = set()
        external: list[str] = []
        for f in self.fields:
            if not f.name.isidentifier() or keyword.iskeyword(f.name) or f.name in seen:
                raise ValueError(f"layout {name}: bad or repeated field name {f.name!r}")
            seen.add(f.name)
            for d in f.names():
                if d not in defined and d not in external:
                    external.append(d)
            if f.dim:
                if f.size != "1":
                    raise ValueError(f"layout {name}: dimension field {f.name} must have size 1")
                if f.name in external:
                    raise ValueError(f"layout {name}: dimension {f.name} is used before the field that stores it")
                defined.add(f.name)
        #: Dimensions the caller gives (not stored in the vector), in order of first use.
        self.dims = tuple(external)
        self.tuple_type = collections.namedtuple(name, [f.name for f in self.fields])
        self._code = {f.name: compile(f.size, "<size>", "eval") for f in self.fields}  # vetted by Field.names
        self._index: Any = None
        self._sizes: dict[tuple, dict[str, int]] = {}
        self.index_type = collections.namedtuple(name + "_index", [f.name for f in self.fields])

    def extend(self, name: str, *fields: Field) -> Layout:
        """A new layout: this one's fields followed by ``fields`` (a subclass's vector)."""
        return Layout(name, self.fields + tuple(fields), mutable=self.mutable)

    def structural(self) -> frozenset[str]:
        """Names of the fields that are the same in every run of a batch (dimensions included)."""
        return frozenset(f.name for f in self.fields if f.structure or f.dim)

    def field(self, name: str) -> Field:
        """The field called ``name``."""
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"layout {self.name} has no field {name!r}")

    # -- sizes and offsets ----------------------------------------------------------------------
    def sizes(self, dims: Mapping[str, int]) -> dict[str, int]:
        """Size of every field for the given dimensions (stored dimensions included in ``dims``)."""
        env = {k: int(v) for k, v in dims.items()}
        key = tuple(sorted(env.items()))
        known = self._sizes.get(key)
        if known is None:  # every run packs its parameters: evaluate the size expressions once per dims
            missing = [d for d in self.dims if d not in env]
            missing += [f.name for f in self.fields if f.dim and f.name not in env]
            if missing:
                raise ValueError(f"layout {self.name} needs the dimension(s) {', '.join(missing)}")
            known = self._sizes[key] = {f.name: self._size_of(f, env) for f in self.fields}
        return dict(known)

    def _size_of(self, f: Field, env: Mapping[str, int]) -> int:
        n = int(eval(self._code[f.name], {"__builtins__": {}}, dict(env)))
        if n < 0:
            raise ValueError(f"layout {self.name}: field {f.name} has negative size {n}")
        return n

    def slices(self, dims: Mapping[str, int]) -> dict[str, slice]:
        """Where each field lies in the vector."""
        out, o = {}, 0
        for name, n in self.sizes(dims).items():
            out[name] = slice(o, o + n)
            o += n
        return out

    def size(self, dims: Mapping[str, int]) -> int:
        """Length of the whole vector."""
        return sum(self.sizes(dims).values())

    def offset(self, name: str, dims: Mapping[str, int]) -> int:
        """Start of field ``name``."""
        return self.slices(dims)[name].start

    # -- Python side ----------------------------------------------------------------------------
    def pack(self, dims: Mapping[str, int], values: Mapping[str, Any]) -> np.ndarray:
        """The vector holding ``values`` (one entry per field, each raveled to its size)."""
        unknown = set(values) - {f.name for f in self.fields}
        if unknown:
            raise ValueError(f"layout {self.name} has no field(s) {', '.join(sorted(unknown))}")
        sizes = self.sizes({**dims, **{f.name: values[f.name] for f in self.fields if f.dim}})
        parts = []
        for f in self.fields:
            if f.name not in values:
                raise ValueError(f"layout {self.name}: no value for field {f.name}")
            v = np.asarray(values[f.name], dtype=float).ravel()
            if v.size != sizes[f.name]:
                raise ValueError(
                    f"layout {self.name}: field {f.name} has {v.size} entries, its size is {sizes[f.name]}"
                )
            parts.append(v)
        return np.concatenate(parts) if parts else np.zeros(0)

    def unpack(self, vector: np.ndarray, dims: Mapping[str, int]) -> Any:
        """Named views into ``vector`` (a NamedTuple; scalars of a parameter layout as floats)."""
        missing = [d for d in self.dims if d not in dims]
        if missing:
            raise ValueError(f"layout {self.name} needs the dimension(s) {', '.join(missing)}")
        env = {k: int(v) for k, v in dims.items()}
        o, items = 0, []
        for f in self.fields:
            if f.dim:
                env[f.name] = int(vector[o])
            n = self._size_of(f, env)
            view = vector[o : o + n]
            if f.dim:
                items.append(env[f.name])
            else:
                items.append(float(view[0]) if (f.size == "1" and not self.mutable) else view)
            o += n
        if o != vector.shape[0]:
            raise ValueError(f"layout {self.name}: vector has {vector.shape[0]} entries, the layout {o}")
        return self.tuple_type(*items)

    # -- compiled side --------------------------------------------------------------------------
    def index_function(self) -> Any:
        """An always-inlined compiled ``at(vector, *dims)``: a NamedTuple of where each field starts.

        A dimension field gives its *value* (read from the vector), every other field its offset,
        so a kernel reads ``params[P.K + i]`` and loops ``range(P.npairs)``. Offsets, not views:
        a NamedTuple of views cost robust 10 % and nn_robust 40 % per run (reference counting of
        each view per sample, measured), and numba 0.68 drops writes through such views when the
        kernel is inlined via the dispatch overload; plain integers have neither problem.
        """
        if self._index is not None:
            return self._index
        from risefly.jit import generated_helper

        lines = [f"def {self.name}_at(vec{''.join(', ' + d for d in self.dims)}):", "    o = 0"]
        for f in self.fields:
            if f.dim:
                lines += [f"    {f.name} = int(vec[o])", f"    f_{f.name} = {f.name}", "    o += 1"]
            else:
                lines += [f"    f_{f.name} = o", f"    o += {f.size}"]
        lines.append(f"    return {self.name}_index({', '.join('f_' + f.name for f in self.fields)})")
        namespace: dict[str, Any] = {f"{self.name}_index": self.index_type}
        exec(compile("\n".join(lines), f"<layout {self.name} index>", "exec"), namespace)  # from the fields
        at = namespace[f"{self.name}_at"]
        at.risefly_layout = self  # what kernel_source.index_layout reads back
        self._index = generated_helper(at)
        return self._index
