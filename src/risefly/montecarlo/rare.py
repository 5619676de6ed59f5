"""Rare failure probabilities by subset simulation (Au & Beck, Prob. Eng. Mech. 16, 2001).

The failure event F = {g(z) > 0} in the standard-normal space of the drawn parameters (every
variable of :mod:`.uncertainty` is a transform of one z) is reached through nested events
F_1 > F_2 > ... > F with F_i = {g > b_i}: level 0 is plain sampling; each threshold b_i is the
(1 - p0) sample quantile of g at its level, and the next level's samples are grown from the
p0 N samples above it by the component-wise ("modified") Metropolis chain of Au & Beck (sec. 4):
per component, a candidate xi_j ~ N(z_j, sigma^2) is accepted with probability
min(1, phi(xi_j)/phi(z_j)); the whole candidate is kept only if it stays in F_i. Then

    P(F) = p0^(levels) * (fraction of the last level's samples in F).

The coefficient of variation follows Au & Beck's eq. (29): delta_i^2 = (1 - p_i)/(p_i N)(1 + gamma_i),
gamma_i from the correlation of the indicator along each chain, and delta^2 = sum delta_i^2
(levels treated as uncorrelated, the usual approximation). The interval reported is
p exp(+-1.96 delta) (log-normal, so it stays positive).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from risefly.errors import InputError


@dataclass
class SubsetResult:
    """Outcome of :func:`subset_simulation`."""

    p: float
    cov: float
    interval: tuple[float, float]
    thresholds: list[float]
    level_p: list[float]
    evaluations: int
    acceptance: list[float] = field(default_factory=list)


def _gamma(indicator: np.ndarray, p: float) -> float:
    """Au & Beck's gamma_i from chains of the failure indicator, shape (chains, length)."""
    nc, ns = indicator.shape
    N = nc * ns
    R0 = p * (1.0 - p)
    if R0 <= 0.0 or ns < 2:
        return 0.0
    gamma = 0.0
    for k in range(1, ns):
        Rk = float(np.sum(indicator[:, : ns - k] * indicator[:, k:])) / (N - k * nc) - p * p
        gamma += 2.0 * (1.0 - k * nc / N) * Rk / R0
    return max(gamma, 0.0)


def subset_simulation(
    g: Callable[[np.ndarray], np.ndarray],
    dim: int,
    n: int = 1000,
    p0: float = 0.1,
    seed: int = 0,
    sigma: float = 1.0,
    max_levels: int = 12,
) -> SubsetResult:
    """Estimate P(g(z) > 0), z ~ N(0, I_dim), by subset simulation.

    Parameters
    ----------
    g : callable
        Maps samples of shape (k, dim) to k failure margins (> 0 fails; +inf allowed).
    dim : int
        Dimension of z.
    n : int
        Samples per level (n p0 must be a whole number of chains).
    p0 : float
        Conditional probability of each level.
    seed : int
        Seed of ``numpy.random.default_rng``.
    sigma : float
        Proposal standard deviation of the component-wise Metropolis step.
    max_levels : int
        Stop (and report the bound reached) after this many levels.

    Returns
    -------
    SubsetResult
    """
    nc = int(round(n * p0))
    if nc < 1 or n % nc != 0 or not 0.0 < p0 < 1.0:
        raise InputError(f"subset simulation: n p0 must divide n (got n = {n}, p0 = {p0})")
    ns = n // nc
    rng = np.random.default_rng(seed)
    Z = rng.standard_normal((n, dim))
    G = np.asarray(g(Z), dtype=float)
    evals = n
    thresholds: list[float] = []
    level_p: list[float] = []
    deltas2: list[float] = []
    accept: list[float] = []
    indicator_chains = None
    for _level in range(max_levels):
        order = np.argsort(-G, kind="stable")
        b = 0.5 * (G[order[nc - 1]] + G[order[nc]])
        if b >= 0.0 or not np.isfinite(b):
            p_last = float(np.mean(G > 0.0))
            level_p.append(p_last)
            ind = indicator_chains(0.0) if indicator_chains else (G > 0.0)[None, :].astype(float)
            deltas2.append(_delta2(p_last, n, ind))
            break
        thresholds.append(float(b))
        level_p.append(p0)
        ind = indicator_chains(b) if indicator_chains else (G > b)[None, :].astype(float)
        deltas2.append(_delta2(p0, n, ind))
        seeds = order[:nc]
        cur_Z = Z[seeds].copy()
        cur_G = G[seeds].copy()
        chain_Z = np.empty((nc, ns, dim))
        chain_G = np.empty((nc, ns))
        chain_Z[:, 0] = cur_Z
        chain_G[:, 0] = cur_G
        moved = 0
        for step in range(1, ns):
            cand = cur_Z + sigma * rng.standard_normal(cur_Z.shape)
            ratio = np.exp(-0.5 * (cand**2 - cur_Z**2))
            keep = rng.random(cur_Z.shape) < np.minimum(1.0, ratio)
            cand = np.where(keep, cand, cur_Z)
            Gc = np.asarray(g(cand), dtype=float)
            evals += nc
            ok = Gc > b
            moved += int(np.sum(ok))
            cur_Z = np.where(ok[:, None], cand, cur_Z)
            cur_G = np.where(ok, Gc, cur_G)
            chain_Z[:, step] = cur_Z
            chain_G[:, step] = cur_G
        accept.append(moved / max(1, nc * (ns - 1)))
        Z = chain_Z.reshape(n, dim)
        G = chain_G.reshape(n)
        cg = chain_G.copy()
        indicator_chains = lambda thr, cg=cg: (cg > thr).astype(float)  # noqa: E731
    else:
        level_p.append(float(np.mean(G > 0.0)))
        deltas2.append(_delta2(level_p[-1], n, (G > 0.0)[None, :].astype(float)))
    p = float(np.prod(level_p))
    cov = math.sqrt(sum(deltas2)) if p > 0 else math.inf
    interval = (p * math.exp(-1.96 * cov), p * math.exp(1.96 * cov)) if p > 0 else (0.0, 0.0)
    return SubsetResult(p, cov, interval, thresholds, level_p, evals, accept)


def _delta2(p: float, n: int, indicator: np.ndarray) -> float:
    if p <= 0.0:
        return math.inf
    gamma = _gamma(indicator, p) if indicator.shape[0] > 1 else 0.0
    return (1.0 - p) / (p * n) * (1.0 + gamma)
