"""The linear surrogate a screen makes: log(simulated mean) = base + A x over the base parameters'
steps and the effects' strengths, its noise (each row's seed scatter, pooled, and the
measurement's own; the rows on one specimen correlated), and its bounded weighted least-squares
fits with the effects' priors."""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .problem import Observation, Problem, log_mean

TRUST_STEPS = 2.0         # how many steps (or probe strengths) from the base a fit may go
# the bounded least squares: small dense problems, where BVLS's active set is exact and trf
# iterates to a tolerance, far slower once a bound is active (bench/diagnosis_speed.py)
LSQ_METHOD = "bvls"


@dataclass
class Surrogate:
    """log(simulated mean) = base + A x, x the base parameters' steps and the effects'
    strengths (in multiples of the probe's); A from the screening evaluations, ``var_a`` the
    variance of each of its entries (paired seeds), ``noise`` the variance of a row's residual
    at the base point (the simulated mean's seed noise and the measurement's own)."""

    base: np.ndarray          # rows
    A: np.ndarray             # rows x columns
    var_a: np.ndarray         # rows x columns
    noise: np.ndarray         # rows
    target: np.ndarray        # log of the measured values
    columns: list[str]
    bounds: tuple[np.ndarray, np.ndarray]
    design_effect: float = 1.0   # chi-square is divided by it (rows on one specimen correlate)
    correlation: np.ndarray | None = None   # rows x rows (row_correlation); None: independent
    # per column with a prior: flat on (lo, hi) with Gaussian tails of sd, in x; the physical
    # range and Effect.prior_sd, or lo = hi for a measurement of the knob (Problem.evidence)
    priors: dict[int, tuple[float, float, float]] = field(default_factory=dict)

    def inflation(self, whitened: np.ndarray) -> float:
        """How much more a pattern ``whitened`` (a noise-whitened column) varies than on
        independent rows, w'Rw / w'w, at least 1: the likelihood ratio of one effect is divided
        by that of its own signature (the E rows of one specimen correlate strongly, its peaks
        much less, so one scalar for all would misjudge both)."""
        if self.correlation is None or not whitened.any():
            return 1.0
        return max(1.0, float(whitened @ self.correlation @ whitened / (whitened @ whitened)))

    def bounds_of(self, col: int) -> tuple[float, float]:
        return float(self.bounds[0][col]), float(self.bounds[1][col])

    def variance(self, x: np.ndarray, cols: list[int]) -> np.ndarray:
        return self.noise + (self.var_a[:, cols] * x**2).sum(axis=1)

    def fit(self, cols: list[int], rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bounded weighted least-squares fit of columns ``cols`` on ``rows``, weighted by
        the noise at the base point and then again at the first fit's point, with the priors'
        tails as penalties; (x, covariance)."""
        a, d = self.A[:, cols], self.target - self.base
        x = np.zeros(len(cols))
        for _ in range(2):
            w = 1.0 / np.sqrt(self.variance(x, cols))
            x = self._solve(a[rows] * w[rows, None], d[rows] * w[rows], cols)
        w = 1.0 / np.sqrt(self.variance(x, cols))
        aw = a[rows] * w[rows, None]
        cov = np.linalg.pinv(aw.T @ aw)
        return x, cov

    def _solve(self, aw: np.ndarray, dw: np.ndarray, cols: list[int]) -> np.ndarray:
        """min |aw x - dw|^2 + the priors' penalty within the bounds. A column past its prior's
        range is refitted held on that side with its tail as one more row: the tail is convex
        and 0 at the edge, so the penalized minimum lies on the side the data chose."""
        from scipy.optimize import lsq_linear
        lo, hi = self.bounds[0][cols].copy(), self.bounds[1][cols].copy()
        x = lsq_linear(aw, dw, (lo, hi), method=LSQ_METHOD).x
        extra_a, extra_d = [], []
        for k, c in enumerate(cols):
            if c not in self.priors:
                continue
            p_lo, p_hi, sd = self.priors[c]
            if p_lo <= x[k] <= p_hi:
                continue
            edge = p_hi if x[k] > p_hi else p_lo
            lo[k], hi[k] = (edge, hi[k]) if x[k] > p_hi else (lo[k], edge)
            row = np.zeros(len(cols))
            row[k] = 1.0 / sd
            extra_a.append(row)
            extra_d.append(edge / sd)
        if not extra_a:
            return x
        return lsq_linear(np.vstack([aw, extra_a]), np.concatenate([dw, extra_d]), (lo, hi),
                          method=LSQ_METHOD).x

    def prior_penalty(self, x: np.ndarray, cols: list[int]) -> float:
        """The priors' -2 log density at x (0 inside their ranges)."""
        total = 0.0
        for xi, c in zip(x, cols):
            if c in self.priors:
                p_lo, p_hi, sd = self.priors[c]
                total += (max(p_lo - xi, xi - p_hi, 0.0) / sd) ** 2
        return total

    def residual(self, x: np.ndarray, cols: list[int]) -> np.ndarray:
        """log(predicted) - log(measured), per row."""
        return self.base + self.A[:, cols] @ x - self.target

    def chi2(self, x: np.ndarray, cols: list[int], rows: np.ndarray) -> float:
        r = self.residual(x, cols)
        return float(np.sum(r[rows] ** 2 / self.variance(x, cols)[rows])) / self.design_effect


def pooled_seed_variance(problem: Problem, logs: np.ndarray) -> np.ndarray:
    """Per row, the seed-to-seed variance of the log value, pooled over the rows of the same
    test, sigma3 and quantity (a 4-seed sd alone is itself too noisy to weigh with)."""
    t = problem.table
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        var = np.nanvar(logs, axis=1, ddof=1)
    out = np.full(len(t), np.nan)
    for _, idx in t.groupby(["test", "sigma3_MPa", "quantity"]).indices.items():
        ok = [i for i in idx if np.isfinite(var[i])]
        if ok:
            out[idx] = np.mean(var[ok])
    return out


def row_correlation(problem: Problem, logs: np.ndarray) -> np.ndarray:
    """The correlation across seeds of the rows measured on one specimen: every test at one H
    and seed runs on the same packing, so their deviations from the seed mean correlate (a stiff
    packing is stiff in every test). Per pair of row kinds (test, sigma3, quantity), pooled over
    H; rows at different H are independent (rows x rows)."""
    t = problem.table
    dev = logs - np.nanmean(logs, axis=1, keepdims=True)
    kind = pd.Series(list(zip(t["test"], t["sigma3_MPa"], t["quantity"]))).factorize()[0]
    h = t["fine_fraction"].to_numpy()
    # one sample per (H, seed), one column per row kind
    samples = np.full((len(np.unique(h)) * dev.shape[1], kind.max() + 1), np.nan)
    for block, value in enumerate(np.unique(h)):
        for row in np.flatnonzero(h == value):
            samples[block * dev.shape[1]:(block + 1) * dev.shape[1], kind[row]] = dev[row]
    corr_kind = np.eye(samples.shape[1])
    for a in range(samples.shape[1]):
        for b in range(a + 1, samples.shape[1]):
            x, y = samples[:, a], samples[:, b]
            ok = np.isfinite(x) & np.isfinite(y)
            if ok.sum() >= 3 and x[ok].any() and y[ok].any():
                corr_kind[a, b] = corr_kind[b, a] = float(
                    np.mean(x[ok] * y[ok]) / np.sqrt(np.mean(x[ok]**2) * np.mean(y[ok]**2)))
    corr = np.where(h[:, None] == h[None, :], corr_kind[np.ix_(kind, kind)], 0.0)
    np.fill_diagonal(corr, 1.0)
    return corr


def design_effect(problem: Problem, corr: np.ndarray) -> float:
    """Kish's design effect of the rows on one specimen, 1 + (m - 1) rho (m the rows per H, rho
    their mean correlation, at least 0): what every chi-square of a fit and a held-out score is
    divided by, a pattern shared by those rows being less certain than independent rows make it."""
    h = problem.table["fine_fraction"].to_numpy()
    same = (h[:, None] == h[None, :]) & ~np.eye(len(h), dtype=bool)
    rho = max(0.0, float(corr[same].mean())) if same.any() else 0.0
    sizes = problem.table.groupby("fine_fraction").size()
    return 1.0 + (float(sizes.mean()) - 1.0) * rho


def build_surrogate(problem: Problem, base: Observation, params: list[Observation],
                    effects: list[Observation]) -> Surrogate:
    """The surrogate of the base point and the screening points (one per base parameter, then
    one per effect): the columns, their variances, the noise, the bounds and the priors."""
    k = len(problem.seeds)
    t = problem.table
    seed_var = pooled_seed_variance(problem, base.log_values)
    meas_rel = (t["std"] / t["value"]).fillna(0.0).to_numpy()
    noise = seed_var / k + meas_rel**2
    columns, a, var_a = [], [], []
    for obs, name in zip(params + effects, [p.name for p in problem.parameters]
                         + [e.name for e in problem.effects]):
        diff = obs.log_values - base.log_values          # paired by seed
        ran = np.isfinite(obs.log_values).any(axis=1)    # rows the effect acts in were run
        paired = np.where(np.isfinite(obs.log_values), base.log_values, np.nan)
        n = np.maximum(np.isfinite(diff).sum(axis=1), 1)
        col = np.where(ran, obs.log_mean - log_mean(paired), 0.0)
        var = np.where(ran, pooled_seed_variance(problem, diff) / n, 0.0)
        columns.append(name)
        a.append(col)
        var_a.append(np.nan_to_num(var))
    steps = problem.steps()
    u0 = np.array([p.to_unit(v) for p, v in zip(problem.parameters, problem.base_values().values())])
    # the linear surrogate is trusted within TRUST_STEPS screening steps of the base point (a
    # fit running to a far bound on a straight line is not a prediction) and within the bounds
    lo = [max(min(-u / s, (1 - u) / s), -TRUST_STEPS) for u, s in zip(u0, steps)]
    hi = [min(max(-u / s, (1 - u) / s), TRUST_STEPS) for u, s in zip(u0, steps)]
    priors = {}
    evidence = problem.evidence()
    for j, e in enumerate(problem.effects):
        s = [e.strength(v) / e.strength(e.probe) for v in e.plausible] + [0.0]
        lo.append(max(min(s), -TRUST_STEPS))
        hi.append(min(max(s), TRUST_STEPS))
        # a prior's or a measurement's knob is linear, so its sd in x is its sd over the
        # probe's strength
        unit = abs(e.strength(e.probe))
        if e.name in evidence:   # measured: a Gaussian about the value, in place of the prior
            m = e.strength(evidence[e.name]["slope"]) / e.strength(e.probe)
            priors[len(problem.parameters) + j] = (m, m, evidence[e.name]["se"] / unit)
        elif e.prior_sd is not None:   # the physical range and its tails' sd, in x
            edges = sorted(e.strength(v) / e.strength(e.probe) for v in e.physical)
            priors[len(problem.parameters) + j] = (*edges, e.prior_sd / unit)
    corr = row_correlation(problem, base.log_values)
    return Surrogate(base.log_mean, np.column_stack(a), np.column_stack(var_a), noise,
                     np.log(t["value"].to_numpy(float)), columns, (np.array(lo), np.array(hi)),
                     design_effect(problem, corr), corr, priors)


def screen(problem: Problem, base: Observation, obs) -> Surrogate:
    """The screening evaluations (through ``obs(point, tests=, seeds=)``) and the surrogate
    they make with the base point's."""
    p = problem
    params = []
    for par, step in zip(p.parameters, p.steps()):
        values = dict(p.base_values())
        values[par.name] = par.from_unit(par.to_unit(values[par.name]) + step)
        params.append(obs({"parameters": values, "effect": None}, seeds=p.screen_seeds))
    effects = [obs({"parameters": p.base_values(), "effect": e.name, "effect_value": e.probe},
                   tests=e.tests, seeds=p.screen_seeds) for e in p.effects]
    return build_surrogate(p, base, params, effects)
