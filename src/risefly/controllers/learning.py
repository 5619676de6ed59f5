"""The learning feedforward shared by the robust-adaptive (Ch. 5) and neural-network (Ch. 6) designs.

Both add ``-D int_0^t Y(s) psi_hat(s) ds`` to the robust law (5.5)/(6.5), with a regressor Y built
from reference-model signals only, and both update the estimate with the gradient law
psi_hat' = Proj(Gamma Y^T r), r = e' + Lambda e (5.8)/(6.13). Because r is not measurable, the
thesis writes the law in integrated form (5.7)/(6.12) (printed there with a stray time
derivative on the left; the right-hand side is psi_hat itself):

    psi_hat = Proj(Gamma [Y^T e - int Y'^T e + int Y^T Lambda e]).

Sampled at t_k (summation by parts of the same expression, no derivative of e is formed):

    G_k = G_{k-1} + Y_k^T (e_k - e_{k-1}) + dt Y_{k-1}^T Lambda e_{k-1},   G_0 = 0,
    psi_hat_k = Proj(Gamma G_k),

with Proj the Ioannou-Sun projection onto the box |psi_hat_i| <= bound_i (applied to the
integrated expression as in (5.7)), and the feedforward integral Xi_{k+1} = Xi_k + dt Y_k psi_hat_k
(forward Euler like the other integrals of the family).

Y has a block structure: it is made of ``nb`` copies of one feature vector ``f`` (length q), block
b sitting in row ``row_b`` of Y; psi_hat is the concatenation of the blocks' q-vectors. Y is never
formed: Y^T v and Y psi_hat are computed from f directly.

Fields (:func:`learning_param_fields`, :func:`learning_state_fields`, appended to the robust
layouts by each controller): parameters [nb, rows (nb), Gamma (p), bound (p)], p = nb q; state
[G (p), Xi (m), f_prev (q), e_prev (m)]; psi_hat is recomputed as Proj(Gamma G) where needed
(:func:`projected_estimate`), not stored every sample.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from risefly.controllers.layout import Field
from risefly.jit import kernel

# e^r - 1 on |r| <= ln 2 / 2 by its Taylor polynomial: Horner coefficients 1/13! .. 1/1!
# (truncation < 5e-18); 2^k bit by bit: (bit, 2^bit) from the highest bit k can have (k <= 55)
_EXPM1_TAYLOR = tuple(1.0 / math.factorial(j) for j in range(13, 0, -1))
_POWERS_OF_TWO = tuple((float(b), 2.0**b) for b in (32, 16, 8, 4, 2, 1))
_LN2_HI = 6.93147180369123816490e-01  # ln 2 split so that k * _LN2_HI is exact (fdlibm's constants)
_LN2_LO = 1.90821492927058770002e-10


@kernel
def tanh_fast(v):
    """tanh(v) with no branch and no libm call, so that a loop over it vectorises.

    tanh|v| = E / (E + 2) with E = e^{2|v|} - 1 = 2^k (e^r - 1) + (2^k - 1), 2|v| = k ln 2 + r,
    |r| <= ln 2 / 2; e^r - 1 by its Taylor polynomial (no cancellation near 0) and 2^k,
    0 <= k <= 55, as a product of exact powers of two chosen by selects. |v| >= 19 gives 1
    (tanh 19 = 1 - 6e-17). Measured against ``np.tanh``: <= 2.3e-16 absolute, 4.5e-16 relative
    (tested), i.e. sigma = tanh of (6.11) to float64 accuracy. The network's 24 features per
    sample on the Osprey are 3 AVX-512 vectors: nn_robust 3.7 -> 3.1 ms per 10 s run.
    """
    a = min(abs(v), 19.0)
    y = 2.0 * a
    k = np.floor(y * 1.4426950408889634 + 0.5)
    r = (y - k * _LN2_HI) - k * _LN2_LO
    q = 0.0
    for coef in _EXPM1_TAYLOR:
        q = q * r + coef
    q = q * r
    s = 1.0  # 2^k; selects, no branch
    for bit, factor in _POWERS_OF_TWO:
        c = k >= bit
        s = s * (factor if c else 1.0)
        k = k - (bit if c else 0.0)
    em1 = s * q + (s - 1.0)
    t = em1 / (em1 + 2.0)
    return t if v >= 0.0 else -t


def learning_param_fields(q: str) -> tuple[Field, ...]:
    """Parameter fields of the learning feedforward for a feature vector of ``q`` entries."""
    return (
        Field("nb", dim=True, doc="number of blocks of Y"),
        Field("rows", "nb", "row of Y of each block", structure=True),
        Field("Gamma", f"nb*({q})", "diagonal of the learning gain (5.8)/(6.13)"),
        Field("bound", f"nb*({q})", "projection box |psi_hat_i| <= bound_i"),
    )


def learning_state_fields(q: str) -> tuple[Field, ...]:
    """State fields of the learning feedforward for a feature vector of ``q`` entries."""
    return (
        Field("G", f"nb*({q})", "integrated gradient G_k (psi_hat = Proj(Gamma G))", integral=True),
        Field("Xi", "m", "int_0^t Y psi_hat", integral=True),
        Field("f_prev", q, "features of the previous sample"),
        Field("e_prev", "m", "e of the previous sample"),
    )


def projected_estimate(P: Any, S: Any) -> np.ndarray:
    """psi_hat = Proj(Gamma G) from a controller's named parameter and state fields."""
    return np.clip(P.Gamma * S.G, -P.bound, P.bound)


@kernel
def learning_feedforward(params, P, state, S, first, dt, e, D, Lam, f, u):
    """Update psi_hat from (e, f) and add -D Xi_k to u (see module docstring).

    ``P``, ``S`` are the named offsets of the controller's parameter and state fields (the
    learning fields among them); the pass works on views of those fields indexed by loop
    counters: with a runtime offset numba must handle negative indices, which keeps LLVM from
    vectorising the pass (measured 2x slower).
    """
    m = e.shape[0]
    nb = P.nb
    q = f.shape[0]
    p = nb * q
    rows = params[P.rows : P.rows + nb]
    gam = params[P.Gamma : P.Gamma + p]
    bnd = params[P.bound : P.bound + p]
    G = state[S.G : S.G + p]
    Xi = state[S.Xi : S.Xi + m]
    fp = state[S.f_prev : S.f_prev + q]
    ep = state[S.e_prev : S.e_prev + m]
    if first:
        for j in range(p):
            G[j] = 0.0
        for i in range(m):
            Xi[i] = 0.0
    for i in range(m):
        u[i] -= D[i] * Xi[i]
    # one pass per block: G_k, psi_hat_k = Proj(Gamma G_k), and Xi_{k+1} = Xi_k + dt Y_k psi_hat_k
    for b in range(nb):
        i = int(rows[b])
        de = 0.0 if first else e[i] - ep[i]
        le = 0.0 if first else dt * Lam[i] * ep[i]
        acc = 0.0
        for l in range(q):
            k = b * q + l
            fl = f[l]
            g = G[k] + fl * de + fp[l] * le
            G[k] = g
            lim = bnd[k]
            acc += fl * min(max(gam[k] * g, -lim), lim)
        Xi[i] += dt * acc
    for l in range(q):
        fp[l] = f[l]
    for i in range(m):
        ep[i] = e[i]
