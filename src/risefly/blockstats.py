"""Sums, means and squared deviations of signals, folded in block by block of samples.

The engine's streamed metrics (:func:`risefly.engine.kernel.run_loop`) and
:func:`risefly.metrics.compute_metrics` on a record use the same update: a block of one signal's
samples, contiguous in memory, is reduced on its own (sums that vectorise) and combined with the
samples before it.
"""

from __future__ import annotations

from risefly.jit import kernel

#: Samples per block (the engine's ring of the steady-state window is a whole number of blocks).
BLOCK = 256


@kernel
def fold_signal(acc, mean_at, m2_at, sq_at, block, row, nb, count):
    """Fold ``block[row, :nb]`` into ``acc[mean_at]``, ``acc[m2_at]`` (squared deviations), ``acc[sq_at]``.

    ``count``: the samples folded in once this block is, the block's ``nb`` included.

    Chan, Golub and LeVeque's pairwise update: the block's own mean and squared deviations (two
    passes), then mean += d nb / n, M2 += M2_b + d^2 n_a nb / n with d the difference of the means;
    no E[c^2] - E[c]^2 cancellation, and the block sums vectorise.
    """
    s = 0.0
    for r in range(nb):
        s += block[row, r]
    mb = s / nb
    d2 = 0.0
    sq = 0.0
    for r in range(nb):
        c = block[row, r]
        d2 += (c - mb) * (c - mb)
        sq += c * c
    na = count - nb
    d = mb - acc[mean_at]
    acc[mean_at] += d * (nb / count)
    acc[m2_at] += d2 + d * d * (na * (nb / count))
    acc[sq_at] += sq
