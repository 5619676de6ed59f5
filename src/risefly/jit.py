"""The compilation settings every compiled part of risefly shares (one definition).

``FAST`` are the LLVM fast-math flags of the kernels: reassociation and FMA contraction shorten
the serial dependency chain of the closed loop (e -> u -> x' -> x -> e); no ``nnan``/``ninf``, so
NaN and Inf still propagate and the divergence checks keep working. Results stay deterministic.

``kernel`` compiles a function that is always inlined into its caller (a controller kernel, a
row product): each closed loop gets one straight piece of machine code. ``loop`` compiles an
entry point called from Python (a closed loop, one flight sample).
"""

from __future__ import annotations

from numba import njit

FAST = {"reassoc", "contract", "nsz", "arcp"}

#: Decorator of inlined compiled helpers (controller kernels, row products).
kernel = njit(cache=True, nogil=True, error_model="numpy", inline="always", fastmath=FAST)

#: Decorator of compiled entry points called from Python.
loop = njit(cache=True, nogil=True, error_model="numpy", fastmath=FAST)
