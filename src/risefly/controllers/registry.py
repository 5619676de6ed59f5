"""The controller registry: filled when a controller class is defined, read by everything else.

A leaf module (it imports no controller), so the engine's compile-time dispatch, the CLI's
choices, the flyable set and the tests' parametrisation can all read it without import circles.
:class:`risefly.controllers.base.Controller` registers every subclass that declares its own
``kernel`` (or ``kind``).

**Kinds.** The ``kind`` is the engine's compile-time tag (:func:`risefly.controllers.dispatch.kind_tag`).
risefly's own laws number theirs 1..63 by hand. A law defined anywhere else (a user's module) never
picks one: the registry assigns ``USER_KIND_BASE`` plus a 24-bit hash of the class's module, name
and module source. A ``kind`` such a class declares is replaced, or refused when it claims another
law's kind (a copied class, most likely). So two packages' laws do not collide (a clash of hashes
is refused at definition, naming both), and editing a law's module gives it a new tag, hence new
machine code, never the cached code of its old version (numba's cache does not follow the kernels
a loop calls).

**Import paths.** :func:`resolve` also accepts ``"package.module:Class"`` (a scenario's
``[controller] name``, ``--controller``), or the name of an entry point a package declares in the
group ``risefly.controllers``: it imports the module, which registers the class, and
names the module in ``$RISEFLY_CONTROLLERS`` so that the processes risefly starts afterwards
(``precompile``'s workers, a sweep's local Dask workers) import it too.
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
import zlib
from pathlib import Path
from typing import Any

#: Controller classes by name, ordered by kind.
CONTROLLERS: dict[str, Any] = {}
#: Compiled kernel of each controller kind.
KERNELS: dict[int, Any] = {}
_KIND_OWNER: dict[int, str] = {}

#: Kinds from here up are assigned (user laws); risefly's own are below MAX_OWN_KIND.
USER_KIND_BASE = 1 << 24
TAG_BITS = 24
MAX_OWN_KIND = 64
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def own(cls: Any) -> bool:
    """Whether a controller class is one of risefly's own laws (numbered by hand, below ``MAX_OWN_KIND``)."""
    return cls.__module__ == "risefly" or cls.__module__.startswith("risefly.")


def _assigned_kind(cls: Any) -> int:
    """USER_KIND_BASE + a 24-bit hash of the class's module, qualified name and module source."""
    try:
        source = Path(inspect.getsourcefile(cls) or "").read_bytes()
    except (OSError, TypeError):  # defined outside a file: its kernel's bytecode stands in for the source
        code = getattr(getattr(cls.kernel, "py_func", None), "__code__", None)
        source = code.co_code if code is not None else b""
    bits = zlib.crc32(f"{cls.__module__}:{cls.__qualname__}\n".encode() + source) & ((1 << TAG_BITS) - 1)
    return USER_KIND_BASE + (bits or 1)  # at least one bit: the tag is told from an own law's by it


def register(cls: Any) -> None:
    """Add a controller class (called from ``Controller.__init_subclass__``)."""
    name = cls.name
    if not isinstance(name, str) or not _IDENTIFIER.fullmatch(name):  # it names C symbols (rf_<name>_step)
        raise TypeError(f"controller class {cls.__qualname__}: name must match [A-Za-z_][A-Za-z0-9_]*, got {name!r}")
    if own(cls):
        kind = cls.kind
        if not isinstance(kind, int) or not 1 <= kind < MAX_OWN_KIND:
            raise TypeError(f"controller {name}: kind must be an int in 1..{MAX_OWN_KIND - 1}, got {kind!r}")
    else:
        declared = cls.__dict__.get("kind")
        if declared in _KIND_OWNER and _KIND_OWNER[declared] != name:  # a copy of another law's class, most likely
            raise TypeError(f"controller {name}: kind {declared} is already used by {_KIND_OWNER[declared]}; leave "
                            "kind out (the registry assigns a law outside risefly its tag)")  # fmt: skip
        kind = cls.kind = _assigned_kind(cls)
    old = CONTROLLERS.get(name)
    if old is not None and not own(old) and old.__module__ == cls.__module__:  # the module was reloaded
        del KERNELS[old.kind], _KIND_OWNER[old.kind]
    elif old is not None and old.kind != kind:
        raise TypeError(f"controller name {name!r} is already registered (by {old.__module__}.{old.__qualname__}); "
                        "rename one of them")  # fmt: skip
    if kind in _KIND_OWNER and _KIND_OWNER[kind] != name:
        raise TypeError(f"controller {name}: kind {kind} is already used by {_KIND_OWNER[kind]}"
                        + ("" if own(cls) else " (their 24-bit tags collide: rename one class)"))  # fmt: skip
    _KIND_OWNER[kind] = name
    CONTROLLERS[name] = cls
    KERNELS[kind] = cls.kernel
    ordered = sorted(CONTROLLERS.items(), key=lambda item: item[1].kind)
    CONTROLLERS.clear()
    CONTROLLERS.update(ordered)


def resolve(name: str) -> Any:
    """The controller class called ``name``: a registered name, or an import path ``module:Class``.

    Raises
    ------
    KeyError
        With the one-line reason (unknown name, a module that does not import, no such class, a
        class that is not a controller).
    """
    if name in CONTROLLERS:
        return CONTROLLERS[name]
    if ":" not in name:
        point = _entry_point(name)
        if point is None:
            raise KeyError(f"unknown controller {name!r}; use one of {', '.join(CONTROLLERS)}, or an import path "
                           "package.module:Class")  # fmt: skip
        name = point
    module, _, attr = name.partition(":")
    try:
        mod = importlib.import_module(module)
    except Exception as exc:  # noqa: BLE001 - whatever the user's module raises, one line
        raise KeyError(f"controller {name!r}: module {module!r} does not import ({type(exc).__name__}: {exc}); "
                       "put its folder on PYTHONPATH or install it") from None  # fmt: skip
    cls = getattr(mod, attr, None)
    if cls not in CONTROLLERS.values():
        what = "has no such class" if cls is None else "is not a risefly controller (a Controller subclass, kernel)"
        raise KeyError(f"controller {name!r}: {module} {what}")
    mods = [m for m in os.environ.get("RISEFLY_CONTROLLERS", "").split(",") if m]
    if module not in mods:  # the processes risefly starts from here on import it too
        os.environ["RISEFLY_CONTROLLERS"] = ",".join([*mods, module])
    return cls


def _entry_point(name: str) -> str | None:
    """The import path an installed package declares for ``name`` (group ``risefly.controllers``), if any.

    Read only when a name is not registered: scanning the installed packages' metadata costs tens of
    milliseconds, which a run of a shipped law does not pay.
    """
    from importlib.metadata import entry_points

    found = [ep.value for ep in entry_points(group="risefly.controllers") if ep.name == name]
    return found[0].replace(" ", "") if found else None


def controller_of_kind(kind: int) -> Any:
    """The controller class of ``kind``."""
    for cls in CONTROLLERS.values():
        if cls.kind == kind:
            return cls
    raise KeyError(f"no controller has kind {kind}")


def flyable() -> tuple[str, ...]:
    """Names of the controllers that can fly a black-box plant (JSBSim, a rig)."""
    return tuple(name for name, cls in CONTROLLERS.items() if cls.flyable)
