"""What the measurements can tell of each effect: its signature with what the base parameters can
make projected out (how much of it a recalibration absorbs, how alike two effects look) and the
analytic power of the likelihood-ratio test that names it."""
from __future__ import annotations

import math

import numpy as np

from .problem import Problem
from .surrogate import Surrogate

ALPHA = 0.05              # family-wise false-positive rate of naming an effect
POWER = 0.9               # the power at which an effect's smallest detectable size is given
SIZE_OF_INTEREST = 0.2    # the effect size (largest relative move of a quantity) power is quoted at


def whitened_residual_columns(problem: Problem, s: Surrogate) -> tuple[np.ndarray, np.ndarray]:
    """Each effect's sensitivity column weighted by the noise, before and after projecting out
    what the base parameters' columns can make (columns: effects)."""
    from scipy.linalg import orth
    n_par = len(problem.parameters)
    w = 1.0 / np.sqrt(s.noise)
    # a basis of what the base parameters can make: of their columns' span only, so that a
    # parameter that moved nothing (an inert column of zeros) takes no direction away
    q = orth(s.A[:, :n_par] * w[:, None])
    cols = s.A[:, n_par:] * w[:, None]
    return cols, cols - q @ (q.T @ cols)


def absorbed_by_base(problem: Problem, s: Surrogate) -> dict[str, float]:
    """Per effect, the share (0-1) of its signature that a change of the base parameters makes as
    well: near 1, these measurements cannot tell the effect from a recalibration."""
    cols, left = whitened_residual_columns(problem, s)
    out = {}
    for j, e in enumerate(problem.effects):
        total = float(cols[:, j] @ cols[:, j])
        out[e.name] = 1.0 - float(left[:, j] @ left[:, j]) / total if total > 0 else 1.0
    return out


def size_strength(s: Surrogate, col: int, size: float) -> float:
    """The strength at which column ``col`` moves the most affected measured quantity by the
    relative ``size`` (the effect size of the power figures)."""
    peak = float(np.abs(s.A[:, col]).max())
    return math.log1p(size) / peak if peak > 0 else math.inf


def detectability(problem: Problem, s: Surrogate,
                  sizes: tuple[float, ...] = (SIZE_OF_INTEREST,)) -> dict[str, dict]:
    """Per effect, what the likelihood-ratio test against the base refit can find in these data
    (an analytic power analysis on the surrogate): the ratio's noncentrality after the base
    parameters absorb what they can of the effect's signature, at the Bonferroni-corrected
    level; the power at each of ``sizes``, the smallest size named with POWER probability and
    whether that lies in the effect's plausible range, and by how much every row's noise variance
    would have to fall (more seeds, more specimens) for POWER at SIZE_OF_INTEREST. The naming
    also asks a better held-out score and the reruns' confirmation: these are upper bounds."""
    from scipy import optimize, stats
    n_par = len(problem.parameters)
    _, left = whitened_residual_columns(problem, s)
    critical = float(stats.chi2.isf(ALPHA / len(problem.effects), 1))
    # the noncentrality at which the test rejects with probability POWER
    needed = optimize.brentq(lambda lam: stats.ncx2.sf(critical, 1, lam) - POWER, 1e-9, 1e4)
    out = {}
    for j, e in enumerate(problem.effects):
        per_strength2 = float(left[:, j] @ left[:, j]) / s.inflation(left[:, j])
        col = n_par + j
        lo, hi = s.bounds_of(col)

        def lam(size: float) -> float:
            return per_strength2 * size_strength(s, col, size) ** 2

        t90 = math.sqrt(needed / per_strength2) if per_strength2 > 0 else math.inf
        size90 = math.expm1(float(np.abs(s.A[:, col]).max()) * t90) if math.isfinite(t90) else math.inf
        at = lam(SIZE_OF_INTEREST)
        out[e.name] = {
            "power": {f"{x:g}": float(stats.ncx2.sf(critical, 1, lam(x))) for x in sizes},
            "detectable_size": size90 if math.isfinite(size90) else None,
            "detectable_within_range": bool(t90 <= max(abs(lo), abs(hi))),
            "noise_reduction_needed": needed / at if at > 0 else None}
    return out


def signature_cosines(problem: Problem, s: Surrogate, named: str) -> dict[str, float]:
    """|cos| between each effect's signature and the named one's, what the base parameters can
    make projected out of both: 1 means the data cannot tell them apart."""
    _, left = whitened_residual_columns(problem, s)
    ref = left[:, [e.name for e in problem.effects].index(named)]
    out = {}
    for j, e in enumerate(problem.effects):
        denom = np.linalg.norm(left[:, j]) * np.linalg.norm(ref)
        out[e.name] = float(abs(left[:, j] @ ref) / denom) if denom > 0 else 0.0
    return out
