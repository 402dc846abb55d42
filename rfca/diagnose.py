"""`rfca diagnose`: where a model and the measurements disagree, which effect of the library
(rfca.effects) the disagreement supports, and the gap once it is added, on conditions the fit did
not see (docs/methods.md, "Diagnosis").

The stages, all of their DEM runs through executor.RunPool (content-addressed in DIR/runs, the
specimens built once in the shared cache, Dask): a rerun of the same command resumes, and every
number follows from the runs, so a resumed diagnosis equals an uninterrupted one.

    base      the base campaign at every measured condition on K seeds: the disagreement map
    screen    a step of each base parameter (in its unit coordinate) and each effect at its probe
              value (in the tests it acts in), on half the seeds: the change of the log of every
              simulated mean against the base point's runs on the same specimens (common random
              numbers), and its noise from those pairs
    fit       on the linear surrogate they make, the base model refitted and each effect fitted
              together with the base parameters, by weighted bounded least squares; each judged
              on held-out conditions (leave one condition out) with 2 per parameter added (AIC), and by
              the likelihood ratio against the base refit, Bonferroni-corrected over the effects
    confirm   real reruns of each fold's held-out conditions at the values fitted without them,
              for the base refit (gap_before) and the best effect (gap_after); the effect is named
              only if the reruns confirm its gain

with_effect.toml is then the base campaign with the named effect and the base parameters fitted
on every condition (`rfca campaign` runs it).

The noise of a simulated mean is the seed-to-seed scatter (pooled over H per test, sigma3 and
quantity) over K; the measured std is the measurement's own uncertainty; the surrogate adds the
noise of its sensitivities at the fitted point.
"""
from __future__ import annotations

import math
import shutil
import sys
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from . import __version__, archive, measured, results
from .calibrate import Parameter, parameters_from, positive
from .campaign import Campaign, measured_campaign_toml, numeric_parameter
from .effects import Effect, select
from .engines import get_engine
from .errors import InputError
from .executor import RunPool
from .runspec import RunSpec
from .workspace import claim_directory, without_nan, write_json_atomic, write_text_atomic

ALPHA = 0.05              # family-wise false-positive rate of naming an effect
PENALTY = 2.0             # held-out chi-square added per fitted parameter (Akaike)
SEPARATION_CHI2 = 4.0     # an effect fitting within this of the best cannot be told from it
SAME_SIGNATURE = 0.95     # |cos| of two signatures (base part projected out) that are one
SIGNIFICANT_P = 0.05      # a disagreement row stands out from the noise below this p-value
SCREEN_STEP = 0.15        # a base parameter's screening step in its unit coordinate
TRUST_STEPS = 2.0         # how many steps (or probe strengths) from the base a fit may go
POWER = 0.9               # the power at which an effect's smallest detectable size is given
SIZE_OF_INTEREST = 0.2    # the effect size (largest relative move of a quantity) power is quoted at
# the bounded least squares: small dense problems, where BVLS's active set is exact and trf
# iterates to a tolerance, far slower once a bound is active (bench/diagnosis_speed.py)
LSQ_METHOD = "bvls"
POROSITY_SLOPE_KEY = "porosity_slope_per_H"   # the knob measured densities speak of
RESULT_FILE, TOML_FILE = "diagnosis.json", "with_effect.toml"
STAGES = ("base", "screen", "confirm")


@dataclass(frozen=True)
class Problem:
    """What a diagnosis is: the base campaign, the measurements, the base parameters refitted
    with every effect, the effects tried, the seeds, and the groups held out in turn."""

    base: Campaign
    data: measured.Measured
    parameters: tuple[Parameter, ...]
    effects: tuple[Effect, ...]
    seeds: tuple[int, ...]

    @property
    def table(self) -> pd.DataFrame:
        return self.data.table

    def folds(self) -> list[np.ndarray]:
        """Row masks of the held-out groups: one per measured condition (test, H, sigma3), all of
        its quantities together; with one test measured, that is leave one H out."""
        t = self.table
        keys = list(zip(t["test"], t["fine_fraction"], t["sigma3_MPa"]))
        return [np.array([k == x for k in keys]) for x in sorted(set(keys))]

    def base_values(self) -> dict[str, float]:
        values = {**self.base.material.to_dict(), **self.base.options.to_dict()}
        return {p.name: float(values[p.name]) for p in self.parameters}

    def steps(self) -> np.ndarray:
        """Each base parameter's screening step in its unit coordinate (downwards near the top)."""
        u0 = [p.to_unit(v) for p, v in zip(self.parameters, self.base_values().values())]
        return np.array([SCREEN_STEP if u + SCREEN_STEP <= 1 else -SCREEN_STEP for u in u0])

    def campaign(self, point: dict) -> Campaign:
        """The base campaign at a point: {"parameters": {...}, "effect": name or None,
        "effect_value": value}."""
        c = self.base.with_values(point["parameters"])
        if point.get("effect"):
            e = next(e for e in self.effects if e.name == point["effect"])
            c = replace(c, options=e.options(point["effect_value"], c.options))
        return c

    @property
    def screen_seeds(self) -> tuple[int, ...]:
        """The seeds a screening step runs on: half of them (at least 2), paired with the base
        point's runs on the same specimens."""
        return self.seeds[:max(2, math.ceil(len(self.seeds) / 2))]

    def specs(self, point: dict, rows: np.ndarray | None = None,
              tests: tuple[str, ...] | None = None,
              seeds: tuple[int, ...] | None = None) -> list[RunSpec]:
        """The runs of a point at the conditions of ``rows`` (all), in ``tests`` (all), on
        ``seeds`` (all K)."""
        t = self.table if rows is None else self.table[rows]
        conditions = sorted({(a, b, c) for a, b, c in zip(t["test"], t["fine_fraction"],
                                                          t["sigma3_MPa"])})
        campaign = self.campaign(point)
        version = get_engine(self.base.engine).profile().version
        return [campaign.run_spec(test, h, s3, seed, version) for test, h, s3 in conditions
                if tests is None or test in tests for seed in (seeds or self.seeds)]

    def evidence(self) -> dict[str, dict]:
        """Measurements of an effect's own knob in the measured data, by effect: the porosity
        slope per H that a laboratory table's densities imply (rfca.measured), for an effect
        whose knob is porosity_slope_per_H. The diagnosis fits them as data beside the rows."""
        keyed = [e for e in self.effects if e.key == POROSITY_SLOPE_KEY]
        slope = self.data.porosity_slope() if keyed else None   # densities read only if tried
        return {e.name: slope for e in keyed if slope is not None}

    def identity(self) -> dict:
        return {"base_campaign": self.base.source, "measured": self.table.to_dict("list"),
                "evidence": self.evidence(),
                "parameters": [[p.name, p.lo, p.hi] for p in self.parameters],
                "effects": [e.name for e in self.effects], "seeds": list(self.seeds),
                "conversion": self.data.provenance()["conversion"]}

    def planned_runs(self) -> dict[str, int]:
        """The DEM runs of every stage (at most: confirmation reruns the best effect only if
        one stands out)."""
        n = len(self.specs(self.base_point()))
        b, few = self.base_point(), self.screen_seeds
        screen = len(self.specs(b, seeds=few)) * len(self.parameters) + sum(
            len(self.specs(b, tests=e.tests, seeds=few)) for e in self.effects)
        return {"base": n, "screen": screen, "confirm": 2 * n}

    def base_point(self) -> dict:
        return {"parameters": self.base_values(), "effect": None}

    def report_runs(self) -> set[str]:
        """The base campaign's runs a report draws (one per H): they keep their particles and
        contact table."""
        return archive.drawn_runs(self.specs(self.base_point()))


@dataclass
class Observation:
    """One evaluated point: per measured row and seed, the log of the simulated value."""

    point: dict
    log_values: np.ndarray     # rows x seeds (NaN: not run there, or failed)
    runs: list[str]
    table: pd.DataFrame        # the runs' results table

    @property
    def log_mean(self) -> np.ndarray:
        """Log of the mean over seeds, per row (NaN where nothing ran)."""
        return log_mean(self.log_values)


def log_mean(logs: np.ndarray) -> np.ndarray:
    """Log of the mean over the seeds (columns) of per-run log values."""
    with warnings.catch_warnings():   # rows that were not run are all NaN: NaN is their answer
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.log(np.nanmean(np.exp(logs), axis=1))


def run_specs(specs: list[RunSpec], out: Path, pool: RunPool, cache: Path,
              retries: int) -> pd.DataFrame:
    """The DEM: run what of ``specs`` is not done yet; their results table."""
    pool.run(specs, out, cache, retries, progress="bar")
    return results.results_table(out, specs)


def observe(problem: Problem, point: dict, out: Path, pool: RunPool, cache: Path,
            rows: np.ndarray | None = None, tests: tuple[str, ...] | None = None,
            seeds: tuple[int, ...] | None = None) -> Observation:
    """Run a point (at ``rows``, in ``tests``, on ``seeds``) and read its values at every
    measured row."""
    specs = problem.specs(point, rows, tests, seeds)
    table = run_specs(specs, out, pool, cache, problem.base.retries)
    per_seed, _ = measured.replicates(table, problem.data)
    values = per_seed.reindex(columns=list(problem.seeds)).to_numpy(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        logs = np.where(values > 0, np.log(values), np.nan)
    if rows is not None:
        logs[~rows] = np.nan
    return Observation(point, logs, [s.run_hash() for s in specs], table)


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


def nameable(candidate: dict) -> bool:
    """A candidate that may be named: significant, at a physically plausible value."""
    return candidate["significant"] and not candidate["implausible"]


def point_of(problem: Problem, x: np.ndarray, effect: Effect | None) -> dict:
    """The parameter values (4 significant digits: stable run identities) of a fitted x."""
    steps = problem.steps()
    values = {}
    for p, v, s, xi in zip(problem.parameters, problem.base_values().values(), steps, x):
        values[p.name] = float(f"{p.from_unit(p.to_unit(v) + s * xi):.4g}")
    point = {"parameters": values, "effect": effect.name if effect else None}
    if effect is not None:   # a strength within 1e-6 of off is off (bounded fits stop near it)
        t = x[-1] if abs(x[-1]) > 1e-6 else 0.0
        point["effect_value"] = float(f"{effect.at_strength(t * effect.strength(effect.probe)):.4g}")
    return point


def excess_gap(gap: float, floor: float) -> float:
    """The part (%) of an RMS gap beyond the noise floor, sqrt(gap^2 - floor^2) (0 below it):
    what a better model could still remove."""
    return math.sqrt(max(gap**2 - floor**2, 0.0))


def excess_chi2(chi2: float, n_rows: int, design_effect: float) -> float:
    """The part of a held-out chi-square beyond what the noise alone gives (its expectation, the
    rows' count over the design effect), 0 below it: an estimate of the noncentrality, the squared
    gap in units of each row's own noise that a better model could still remove. Unlike the RMS
    excess it weighs a row by its noise: a 10% gap on a UCT peak (seed noise 11% on quick) counts
    a seventh of one on a tension E (4%)."""
    return max(chi2 - n_rows / design_effect, 0.0)


def gap_pct(residual: np.ndarray) -> float:
    """RMS relative gap (%) of log residuals."""
    r = residual[np.isfinite(residual)]
    return float(100 * np.sqrt(np.mean(np.expm1(r) ** 2))) if len(r) else math.nan


def candidates(problem: Problem, s: Surrogate) -> list[dict]:
    """The base refit and every effect on the surrogate: all-condition fit, held-out score and
    evidence, best first (the base refit is the first entry's reference)."""
    from scipy import stats
    n_par = len(problem.parameters)
    everything = np.ones(len(problem.table), bool)
    folds = problem.folds()
    out = []
    for j, e in enumerate([None, *problem.effects]):
        cols = list(range(n_par)) + ([n_par + j - 1] if e else [])
        x, cov = s.fit(cols, everything)
        held = np.full(len(problem.table), np.nan)
        cv_chi2 = 0.0
        fold_points = []
        for mask in folds:
            xk, _ = s.fit(cols, ~mask)
            held[mask] = s.residual(xk, cols)[mask]
            cv_chi2 += s.chi2(xk, cols, mask)
            fold_points.append(point_of(problem, xk, e))
        entry = {"effect": e.name if e else None, "point": point_of(problem, x, e),
                 "chi2": s.chi2(x, cols, everything), "cv_chi2": cv_chi2,
                 "score": cv_chi2 + PENALTY * len(cols),
                 "held_out_gap_pct": gap_pct(held), "fold_points": fold_points,
                 "n_parameters": len(cols)}
        if e is not None:
            sd = math.sqrt(max(cov[-1, -1], 0.0))
            s_probe = e.strength(e.probe)
            ends = [float(np.clip(x[-1] + z * sd, *s.bounds_of(cols[-1]))) for z in (-1.96, 1.96)]
            vals = sorted(e.at_strength(t * s_probe) for t in ends)
            entry.update(value=entry["point"]["effect_value"], interval_95=vals, unit=e.unit,
                         strength=float(x[-1]), strength_sd=sd, physical=list(e.physical),
                         bound=e.bound, prior_penalty=s.prior_penalty(x, cols),
                         prior_penalty_off=s.prior_penalty(np.zeros(1), cols[-1:]),
                         implausible=e.implausible(entry["point"]["effect_value"]))
        out.append(entry)
    base = out[0]
    absorbed = absorbed_by_base(problem, s)
    power = detectability(problem, s)
    _, left = _whitened_residual_columns(problem, s)
    for j, c in enumerate(out[1:]):
        c["absorbed_by_base"] = absorbed[c["effect"]]
        c["detectability"] = power[c["effect"]]
        # the chi-squares are divided by the design effect; the ratio is judged against the
        # variance of this effect's own signature
        c["variance_inflation"] = s.inflation(left[:, j])
        # a penalized likelihood: the prior's -2 log density at the fitted value is paid from
        # the ratio, and at the off value (the base) credited to it: 0 for a physical range
        # holding the off value, the misfit of the measured knob for a measurement
        lr = max(max(base["chi2"] - c["chi2"], 0.0) * s.design_effect / c["variance_inflation"]
                 + c["prior_penalty_off"] - c["prior_penalty"], 0.0)
        p = float(stats.chi2.sf(lr, 1))
        c.update(likelihood_ratio=lr, p_value=p,
                 p_value_corrected=min(1.0, p * len(problem.effects)),
                 score_gain=base["score"] - c["score"])
        c["significant"] = bool(c["p_value_corrected"] < ALPHA and c["score_gain"] > 0)
    return [base] + sorted(out[1:], key=lambda c: c["score"])


def _whitened_residual_columns(problem: Problem, s: Surrogate) -> tuple[np.ndarray, np.ndarray]:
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
    cols, left = _whitened_residual_columns(problem, s)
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
    _, left = _whitened_residual_columns(problem, s)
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
    _, left = _whitened_residual_columns(problem, s)
    ref = left[:, [e.name for e in problem.effects].index(named)]
    out = {}
    for j, e in enumerate(problem.effects):
        denom = np.linalg.norm(left[:, j]) * np.linalg.norm(ref)
        out[e.name] = float(abs(left[:, j] @ ref) / denom) if denom > 0 else 0.0
    return out


def disagreements(problem: Problem, base_table: pd.DataFrame, s: Surrogate,
                  refit: dict) -> tuple[list[dict], list[dict]]:
    """Every measured row against the base campaign (noise of both sides), with the gap the
    refitted base parameters leave (surrogate); and the patterns of the gap over H and sigma3."""
    from scipy import stats
    compare = measured.compare(base_table, problem.data)
    cols = list(range(len(problem.parameters)))
    x = np.array([p.to_unit(refit["point"]["parameters"][p.name]) - p.to_unit(v)
                  for p, v in zip(problem.parameters, problem.base_values().values())])
    left = s.residual(x / problem.steps(), cols)
    rows = []
    for (_, c), r in zip(compare.iterrows(), left):
        significant = bool(c["gap_p_value"] < SIGNIFICANT_P)
        rows.append({**c.to_dict(), "significant": significant,
                     "direction": ("simulation high" if c["gap_pct"] > 0 else "simulation low")
                     if significant else "within noise",
                     "refit_gap_pct": float(100 * math.expm1(r))})
    frame = pd.DataFrame(rows)
    patterns = []
    for over, by in (("fine_fraction", ["test", "sigma3_MPa", "quantity"]),
                     ("sigma3_MPa", ["test", "fine_fraction", "quantity"])):
        for key, g in frame.groupby(by):
            g = g.dropna(subset=["gap_pct"])
            if g[over].nunique() < 3:
                continue
            for column in ("gap_pct", "refit_gap_pct"):
                fit = stats.linregress(g[over], g[column])
                patterns.append({**dict(zip(by, key)), "over": over, "of": column,
                                 "slope_pct_per_unit": float(fit.slope),
                                 "p_value": float(fit.pvalue), "mean_pct": float(g[column].mean())})
    return rows, patterns


class Diagnosis:
    """A diagnosis directory: its inputs, its runs, diagnosis.json, with_effect.toml, figures."""

    def __init__(self, problem: Problem, out: Path, specimen_cache: Path | None = None) -> None:
        self.problem, self.out = problem, Path(out).resolve()
        self.cache = Path(specimen_cache).resolve() if specimen_cache else self.out / "specimens"

    def run(self, budget_runs: int | None = None, scheduler: str | None = None,
            workers: int | None = None, say=None, dashboard: bool = False,
            layout: str = "analysis", archive: Path | None = None) -> dict:
        """Run the stages (resuming what is on disk) and write the diagnosis. ``layout``: what
        each finished run keeps (executor.RUN_LAYOUTS; by default what the diagnosis reads);
        ``archive``: where each finished run is kept small and restored from
        (executor.RunPool)."""
        say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        p = self.problem
        plan = p.planned_runs()
        total = sum(plan.values())
        if budget_runs is not None and budget_runs < total:
            raise InputError("--budget-runs", budget_runs, f"at least {total} DEM runs for this "
                             f"diagnosis ({', '.join(f'{k} {v}' for k, v in plan.items())}); try "
                             "fewer --effects or --seeds")
        claim_directory(self.out, p.identity(), "diagnose", "measured data, base campaign, "
                        "parameters, effects or seeds")
        if Path(p.data.source).resolve() != self.out / "measured.csv":   # not a resume from it
            shutil.copyfile(p.data.source, self.out / "measured.csv")
        started, runs, planned, reused = time.time(), set(), {}, set()

        def stage(k: int, text: str) -> None:
            done, ran = len(runs), len(runs - reused)   # the ETA from the runs run here
            eta = "" if not ran else (f", about {(time.time() - started) / ran * (total - done) / 60:.0f}"
                                      " min left at most")
            say(f"stage {k}/{len(STAGES)} {STAGES[k - 1]}: {text} ({done} of at most {total} "
                f"runs done{eta})")

        # the report draws the base campaign's runs (results.csv below)
        with RunPool(scheduler, workers, dashboard=dashboard, layout=layout,
                     report_runs=p.report_runs(), archive=archive) as pool:
            def obs(point, rows=None, tests=None, seeds=None):
                # the plan holds every run so far: 'rfca status DIR' follows the diagnosis
                specs = p.specs(point, rows, tests, seeds)
                for s in specs:
                    if s.run_hash() not in planned:
                        planned[s.run_hash()] = results.plan_entry(s)
                results.write_plan(self.out, planned.values(), p.base.source)
                reused.update(s.run_hash() for s in specs if s.run_hash() not in runs
                              and results.run_state(self.out, s.run_hash())[0] == "done")
                o = observe(p, point, self.out, pool, self.cache, rows, tests, seeds)
                runs.update(o.runs)
                return o

            stage(1, f"the base campaign at {len(p.table)} measured rows, {len(p.seeds)} seeds")
            base = obs(p.base_point())
            stage(2, f"{len(p.parameters)} base parameters and {len(p.effects)} effects")
            surrogate = screen(p, base, obs)
            ranked = candidates(p, surrogate)
            refit, best = ranked[0], next((c for c in ranked[1:] if nameable(c)), None)
            stage(3, "held-out reruns of the base refit" + (f" and of {best['effect']}"
                                                          if best else ""))
            confirmed = {m["effect"]: self.held_out(m, obs, surrogate)
                         for m in [refit] + ([best] if best else [])}
            summary = self.verdict(ranked, best, confirmed, surrogate)
            summary["disagreements"], summary["patterns"] = disagreements(p, base.table,
                                                                         surrogate, refit)
        if summary["named_effect"]:
            named = next(c for c in ranked if c["effect"] == summary["named_effect"])
            write_text_atomic(self.out / TOML_FILE, self.toml(named["point"]))
            summary["with_effect"] = {"campaign": TOML_FILE, "point": named["point"]}
        summary.update(runs=len(runs), planned_runs=plan, wall_s=time.time() - started,
                       design_effect=surrogate.design_effect,
                       seeds=list(p.seeds), parameters=[q.name for q in p.parameters],
                       effects=[e.name for e in p.effects], measured=p.data.provenance(),
                       evidence=p.evidence(),
                       gap_base_pct=gap_pct(base.log_mean - surrogate.target),
                       rfca_version=__version__)
        summary = without_nan(summary)
        write_json_atomic(self.out / RESULT_FILE, summary)
        self.draw(summary)
        # results.csv holds the base campaign's runs: 'rfca report DIR' shows them, the lab
        # comparison and the diagnosis
        from . import report
        results.write_tables(self.out, p.specs(p.base_point()))
        report.build(self.out, self.out / "measured.csv", p.data.conversion)
        return summary

    def held_out(self, model: dict, obs, s: Surrogate) -> dict:
        """Real reruns of each fold's conditions at the values fitted without them."""
        p = self.problem
        logs = np.full(len(p.table), np.nan)
        runs = []
        for mask, point in zip(p.folds(), model["fold_points"]):
            o = obs(point, rows=mask)
            logs[mask] = o.log_mean[mask]
            runs += o.runs
        r = logs - s.target
        return {"held_out_gap_pct": gap_pct(r),
                "cv_chi2": float(np.nansum(r**2 / s.noise)) / s.design_effect,
                "n_rows": int(np.isfinite(r).sum()),
                "residual_pct": (100 * np.expm1(r)).tolist(), "runs": len(runs)}

    def verdict(self, ranked: list[dict], best: dict | None, confirmed: dict,
                s: Surrogate) -> dict:
        p = self.problem
        refit = confirmed[None]
        # the RMS gap the noise alone leaves (seeds, measurement): no model does better
        floor = float(100 * np.sqrt(np.nanmean(s.noise)))
        out = {"candidates": ranked, "base_refit": {**ranked[0], "reruns": refit},
               "named_effect": None, "not_separable_from": [], "noise_floor_pct": floor,
               "gap_before": refit["held_out_gap_pct"], "gap_after": None,
               "gap_excess_before": excess_gap(refit["held_out_gap_pct"], floor),
               "gap_excess_after": None,
               "chi2_excess_before": excess_chi2(refit["cv_chi2"], refit["n_rows"],
                                                 s.design_effect),
               "chi2_excess_after": None}
        if best is None:
            out["verdict"] = ("none: no effect improves the held-out fit significantly over the "
                              f"base refit (Bonferroni-corrected p < {ALPHA} and a better score)")
            rejected = [c["effect"] for c in ranked[1:] if c["significant"] and c["implausible"]]
            if rejected:   # what the data alone would have named, and why it is not
                out["verdict"] = ("none: " + ", ".join(rejected) + " would improve it but only "
                                  "outside its physical range (implausible)")
            return out
        mine = confirmed[best["effect"]]
        best["reruns"] = mine
        gain = refit["cv_chi2"] - mine["cv_chi2"]
        if gain <= PENALTY:
            out["verdict"] = (f"none: {best['effect']} led on the surrogate but its held-out "
                              f"reruns did not confirm it (held-out chi2 {mine['cv_chi2']:.1f} "
                              f"against the base refit's {refit['cv_chi2']:.1f})")
            out["unconfirmed"] = best["effect"]
            return out
        cosines = signature_cosines(p, s, best["effect"])
        for c in ranked[1:]:
            c["signature_cosine_with_best"] = cosines[c["effect"]]
        # not separable: fitting every row about as well, and predicting the held-out H about
        # as well or with the same signature (the held-out score can differ only where a fit
        # meets the end of an effect's plausible range)
        twins = [c["effect"] for c in ranked[1:] if c is not best and nameable(c)
                 and c["chi2"] - best["chi2"] < SEPARATION_CHI2
                 and (c["score"] - best["score"] < SEPARATION_CHI2
                      or cosines[c["effect"]] > SAME_SIGNATURE)]
        after = excess_gap(mine["held_out_gap_pct"], floor)
        chi2_after = excess_chi2(mine["cv_chi2"], mine["n_rows"], s.design_effect)
        before = out["chi2_excess_before"]
        out.update(chi2_excess_after=chi2_after,
                   chi2_excess_shrink=1 - chi2_after / before if before > 0 else None)
        out.update(named_effect=best["effect"], not_separable_from=twins,
                   gap_after=mine["held_out_gap_pct"],
                   gap_shrink=1 - mine["held_out_gap_pct"] / refit["held_out_gap_pct"],
                   gap_excess_after=after,
                   gap_excess_shrink=(1 - after / out["gap_excess_before"]
                                      if out["gap_excess_before"] > 0 else None))
        out["verdict"] = (f"{best['effect']} = {best['value']:.4g} {best['unit']}".rstrip()
                          + (f"; not separable from {', '.join(twins)} (the data fit them "
                             f"within {SEPARATION_CHI2:g} chi2 units)" if twins else ""))
        return out

    def toml(self, point: dict) -> str:
        p = self.problem
        sections: dict[str, dict] = {}
        for name, value in point["parameters"].items():
            sections.setdefault(numeric_parameter(name), {})[name] = value
        effect = next(e for e in p.effects if e.name == point["effect"])
        sections.setdefault("options", {}).update(effect.override(point["effect_value"],
                                                                  p.base.options))
        header = (f"# Diagnosed by rfca {__version__} (rfca diagnose; diagnosis.json beside this "
                  f"file):\n# the base campaign with {effect.name} and the base parameters fitted "
                  "with it, run at every measured condition and seed.\n")
        return measured_campaign_toml(p.base, p.data, p.seeds, sections,
                                      f"{p.base.name}-{effect.name}", "measured.csv", header)

    def draw(self, summary: dict) -> None:
        from .report import figures
        fig = figures.diagnosis(summary)
        fig.savefig(self.out / "diagnosis.png", dpi=120)
        figures.plt.close(fig)


def problem_from(measured_path: Path, base: Campaign, effects: str | None, params: list[str] | None,
                 seeds: int, conversion: measured.Conversion | None = None) -> Problem:
    """Check every input of a diagnosis before any engine starts."""
    from . import validate
    seeds = validate.number("--seeds", seeds, 2, 50, integer=True)
    data = measured.read(measured_path, conversion)
    positive(data, "a diagnosis compares relative gaps")
    parameters = parameters_from(params, base, data)
    chosen = select(effects)
    for e in chosen:   # an effect the base's options cannot take is refused before any run
        try:
            e.options(e.probe, base.options)
        except InputError as exc:
            raise InputError("--effects", e.name, f"effects the base campaign's [options] can "
                             f"take: with {e.name} there, {exc.field} = {exc.value!r} is refused "
                             f"(allowed: {exc.allowed}); set it in the base campaign or leave "
                             f"{e.name} out of --effects") from None
    keys = {k for e in chosen for k in e.keys}
    clash = [q.name for q in parameters if q.name in keys]
    if clash:
        raise InputError("--param", ", ".join(clash), "base parameters other than the keys of "
                         "the effects tried")
    problem = Problem(base, data, tuple(parameters), chosen, tuple(range(1, seeds + 1)))
    problem.evidence()   # densities the grain densities cannot hold are refused here
    folds = problem.folds()
    if len(folds) < 3 or data.table["fine_fraction"].nunique() < 2:
        raise InputError("measured data", str(measured_path), "measurements at 3 or more "
                         "conditions and 2 or more H: a diagnosis judges every model on "
                         "conditions held out from its fit, and an effect by its pattern over H")
    n_rows = len(data.table)
    if n_rows - max(int(m.sum()) for m in folds) <= len(parameters) + 1:
        raise InputError("measured data", f"{n_rows} rows", f"more rows than the {len(parameters)}"
                         " base parameters and an effect, with any one H held out")
    return problem


def twin_measurements(campaign: Campaign, seeds: tuple[int, ...], quantities: tuple[str, ...],
                      noise: float, noise_seed: int, out: Path, pool: RunPool,
                      cache: Path) -> pd.DataFrame:
    """Measured data made by rfca (twin experiments): ``campaign`` (its hidden effect in its
    options) on ``seeds``, per condition the mean over seeds of every quantity times a
    lognormal factor of relative sd ``noise``, in the long format; std is the value's standard
    uncertainty: the seed scatter (pooled over H) over sqrt(K) and the added noise."""
    campaign = replace(campaign, seeds=tuple(seeds))
    specs = campaign.run_specs(get_engine(campaign.engine).profile().version)
    data = measured.from_results(run_specs(specs, out, pool, cache, campaign.retries), quantities)
    rng = np.random.default_rng(noise_seed)
    # the scatter pooled over H per test and quantity, as a laboratory reports it: a 2-seed sd
    # of one row alone is itself too noisy to weigh with
    rel = (data["std"] / data["value"]) ** 2
    pooled = rel.groupby([data["test"], data["sigma3_MPa"], data["quantity"]]).transform("mean")
    data["value"] = data["value"] * np.exp(noise * rng.standard_normal(len(data)))
    data["std"] = data["value"] * np.sqrt(pooled / len(seeds) + noise**2)
    return data


def summary_text(summary: dict) -> str:
    """The diagnosis in a few lines."""
    lines = [f"diagnosis: {summary['verdict']}"]
    sig = [d for d in summary["disagreements"] if d["significant"]]
    lines.append(f"  the base campaign: RMS gap {summary['gap_base_pct']:.1f}%, {len(sig)} of "
                 f"{len(summary['disagreements'])} measured rows significantly off")
    for name, m in summary.get("evidence", {}).items():
        lines.append(f"  measured for {name}: {POROSITY_SLOPE_KEY} = {m['slope']:.3g} +- "
                     f"{m['se']:.2g} {m['unit']} ({m['n_mixes']} mixes' densities), fitted as data")
    for c in summary["candidates"][1:]:
        lines.append(f"  {c['effect']:22s} {c['value']:9.4g} {c['unit']:4s} held-out gap "
                     f"{c['held_out_gap_pct']:5.1f}%  score gain {c['score_gain']:+7.1f}  "
                     f"p (corrected) {c['p_value_corrected']:.3g}"
                     + ("  significant" if c["significant"] else "")
                     + (f"  (90% power from {100 * c['detectability']['detectable_size']:.0f}%)"
                        if c["detectability"]["detectable_size"] is not None else "")
                     + (f"\n      implausible: {c['implausible']}" if c["implausible"] else ""))
    after = "-" if summary["gap_after"] is None else f"{summary['gap_after']:.1f}%"
    excess = ("-" if summary["gap_excess_after"] is None
              else f"{summary['gap_excess_after']:.1f}%")
    chi2_after = ("-" if summary.get("chi2_excess_after") is None
                  else f"{summary['chi2_excess_after']:.1f}")
    lines.append(f"  held-out gap (real reruns): base refit {summary['gap_before']:.1f}%, with the "
                 f"named effect {after} (the noise alone leaves {summary['noise_floor_pct']:.1f}%;"
                 f" beyond it: {summary['gap_excess_before']:.1f}% and {excess}; in noise units, "
                 f"held-out chi2 beyond its expectation: {summary['chi2_excess_before']:.1f} and "
                 f"{chi2_after}); {summary['runs']} DEM runs, {summary['wall_s'] / 60:.0f} min")
    return "\n".join(lines)
