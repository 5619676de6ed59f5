"""The controller registry as a test found it: test laws register themselves when their class is defined."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def registry_restored() -> Iterator[None]:
    """Undo every registration made inside the block (later tests in the process see the registry as before)."""
    from risefly.controllers import registry

    tables = (registry.CONTROLLERS, registry.KERNELS, registry._KIND_OWNER)
    saved = [dict(t) for t in tables]
    try:
        yield
    finally:
        for table, before in zip(tables, saved, strict=True):
            table.clear()
            table.update(before)
