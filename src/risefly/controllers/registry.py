"""The controller registry: filled when a controller class is defined, read by everything else.

A leaf module (it imports no controller), so the engine's compile-time dispatch, the CLI's
choices, the flyable set and the tests' parametrisation can all read it without import circles.
:class:`risefly.controllers.base.Controller` registers every subclass that declares its own
``kind`` (the engine's compile-time tag); a repeated ``kind`` or ``name`` is refused at class
definition.
"""

from __future__ import annotations

from typing import Any

#: Controller classes by name, ordered by kind.
CONTROLLERS: dict[str, Any] = {}
#: Compiled kernel of each controller kind.
KERNELS: dict[int, Any] = {}
_KIND_OWNER: dict[int, str] = {}


def register(cls: Any) -> None:
    """Add a controller class (called from ``Controller.__init_subclass__``)."""
    kind, name = cls.kind, cls.name
    if not isinstance(kind, int) or kind < 1:
        raise TypeError(f"controller {name}: kind must be a positive int, got {kind!r}")
    if kind in _KIND_OWNER and _KIND_OWNER[kind] != name:
        raise TypeError(f"controller {name}: kind {kind} is already used by {_KIND_OWNER[kind]}")
    if name in CONTROLLERS and CONTROLLERS[name].kind != kind:
        raise TypeError(f"controller name {name!r} is already registered with kind {CONTROLLERS[name].kind}")
    _KIND_OWNER[kind] = name
    CONTROLLERS[name] = cls
    KERNELS[kind] = cls.kernel
    ordered = sorted(CONTROLLERS.items(), key=lambda item: item[1].kind)
    CONTROLLERS.clear()
    CONTROLLERS.update(ordered)


def flyable() -> tuple[str, ...]:
    """Names of the controllers that can fly a black-box plant (JSBSim, a rig)."""
    return tuple(name for name, cls in CONTROLLERS.items() if cls.flyable)
