"""The compilation settings every compiled part of risefly shares (one definition).

``FAST`` are the LLVM fast-math flags of the kernels: reassociation and FMA contraction shorten
the serial dependency chain of the closed loop (e -> u -> x' -> x -> e); no ``nnan``/``ninf``, so
NaN and Inf still propagate and the divergence checks keep working. Results stay deterministic.

``kernel`` compiles a helper of the compiled loops (a controller kernel, a row product): once per
type signature, as a function of its own that LLVM always inlines into its callers, so each closed
loop still runs as one straight piece of machine code. Inlining at LLVM level rather than numba's
IR level (``inline="always"``) keeps compile time down: numba re-types every IR-inlined copy, and
a loop holds five copies of the plant derivative (Euler and the four RK4 stages). Kernels are
called only from compiled code, so they get no Python or C wrapper. ``loop`` compiles an entry
point called from Python (a closed loop, one flight sample).

Importing this module installs :mod:`risefly.cachelock` (numba's cache index, safe for concurrent
processes); risefly's other compiled modules take ``njit`` from here so that it is installed first.
"""

from __future__ import annotations

from typing import Any

from numba import njit
from numba.core import types
from numba.extending import intrinsic

from risefly.cachelock import install

install()  # before any compiled function of risefly saves to or loads from the cache

FAST = {"reassoc", "contract", "nsz", "arcp"}

#: Decorator of inlined compiled helpers (controller kernels, row products).
kernel = njit(cache=True, nogil=True, error_model="numpy", fastmath=FAST, forceinline=True, no_cpython_wrapper=True,
              no_cfunc_wrapper=True)  # fmt: skip

#: Decorator of compiled entry points called from Python.
loop = njit(cache=True, nogil=True, error_model="numpy", fastmath=FAST)

#: Decorator of the batched engine's lane helpers: inlined at numba's IR level, so the lane loops
#: they hold are vectorised in their caller's context.
lane = njit(cache=True, nogil=True, error_model="numpy", inline="always", fastmath=FAST)

#: Without fast-math, for arithmetic that must round the same in every engine (the noise's
#: Box-Muller, the emulator's plant step): an inlined helper and an entry point.
exact_helper = njit(cache=True, nogil=True, error_model="numpy", inline="always")
exact_loop = njit(cache=True, nogil=True, error_model="numpy")


@kernel
def held(a):
    """Nothing: a read of the array ``a``, for a kernel to call after the branches that read it.

    numba releases an array after its last read. When that read is inside a branch, an inlined
    kernel keeps a reference count increment and decrement per call (atomic operations) that LLVM
    cannot pair and remove; a read on every path after the branch lets it (the batched plant
    derivative: measured on the performance page).
    """


#: Of helpers built at import from declarations (a layout's offsets,
#: :meth:`risefly.controllers.layout.Layout.index_function`): they have no source file, so they are
#: not cached on their own, and are inlined at numba's IR level into the cached functions that call them.
generated_helper = njit(nogil=True, inline="always")


#: The vector width :func:`wide_vectors` asks of LLVM [bits].
WIDE_BITS = 512


@intrinsic
def wide_vectors(typingctx):
    """Nothing at run time: LLVM may use :data:`WIDE_BITS`-bit vectors in the function that calls it.

    LLVM vectorises for 256-bit registers on most AVX-512 processors (its tuning for the clock
    they lose on wide instructions); the batched engine's lane loops (64 lanes, a constant) run
    10 % faster in 512-bit ones on an AVX-512 Xeon, bit for bit the same lanes (measured: the
    performance page), where the single-run loop's short loops ran 15 % slower. So the function
    asks for it itself, through the ``"prefer-vector-width"`` attribute, instead of the whole
    process. A machine without AVX-512 is not affected (its widest vectors stay 256 bits). A kernel
    that LLVM inlines (:data:`kernel`) is vectorised before it is inlined: it must call this too.
    """

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        attrs = builder.function.attributes
        # llvmlite's attribute set accepts only attribute names; LLVM reads this key-value one
        set.add(attrs, f'"prefer-vector-width"="{WIDE_BITS}"')
        return context.get_dummy_value()

    return types.none(), codegen


def specialisation(dispatcher: Any, *args: Any) -> Any:
    """The compiled ``dispatcher`` for the types of ``args``, compiled or loaded from the cache now.

    For an entry point called from Python once per tick with the same arrays (the rig loop's tick):
    a call of it skips numba's type dispatch, which types every NamedTuple argument in Python, on
    every call (0.7 us a NamedTuple of four arrays, measured with numba 0.68; a flat array argument
    is typed in C). Its arguments must keep the types of ``args``: it does not check them.
    """
    from numba import typeof

    return dispatcher.compile(tuple(typeof(a) for a in args))
