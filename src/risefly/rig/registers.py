"""Offsets of a :class:`~risefly.controllers.layout.Layout` as NamedTuples of integers.

The rig's compiled code keeps its state in flat integer and float arrays (the tick's registers, the
decoder's state, the log row), each declared once as a ``Layout``. :func:`constant_starts` turns a
layout whose offsets no dimension moves into a NamedTuple of plain integers: a module-level value
that numba freezes as a compile-time constant, so ``ist[I.state]`` compiles to ``ist[1]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from risefly.controllers.layout import Layout


def starts(layout: Layout, dims: Mapping[str, int]) -> Any:
    """Where each field of ``layout`` starts for ``dims``: its ``index_type`` (a NamedTuple of ints)."""
    return layout.index_type(*(s.start for s in layout.slices(dims).values()))


def constant_starts(layout: Layout) -> Any:
    """:func:`starts` that no dimension moves (only the last field may be sized by one).

    Raises
    ------
    ValueError
        A field before the last is sized by a dimension.
    """
    names = (*layout.dims, *(f.name for f in layout.fields if f.dim))
    at0, at1 = (starts(layout, dict.fromkeys(names, k)) for k in (0, 1))
    if at0 != at1:
        raise ValueError(f"layout {layout.name}: a field before the last is sized by a dimension")
    return at0


def ordinals(layout: Layout) -> Any:
    """Each field's number in ``layout`` (its entry in a table of offsets)."""
    return layout.index_type(*range(len(layout.fields)))
