"""The fit stage and the verdict: the base refit and each effect fitted on the surrogate, judged
on held-out conditions and by the likelihood ratio (`candidates`), and what the held-out reruns
confirm of the best (`verdict`)."""
from __future__ import annotations

import math

import numpy as np

from ..effects import Effect
from .power import (ALPHA, absorbed_by_base, detectability, signature_cosines,
                    whitened_residual_columns)
from .problem import Problem
from .surrogate import Surrogate

PENALTY = 2.0             # held-out chi-square added per fitted parameter (Akaike)
SEPARATION_CHI2 = 4.0     # an effect fitting within this of the best cannot be told from it
SAME_SIGNATURE = 0.95     # |cos| of two signatures (base part projected out) that are one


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
    _, left = whitened_residual_columns(problem, s)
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


def verdict(problem: Problem, ranked: list[dict], best: dict | None, confirmed: dict,
            s: Surrogate) -> dict:
    """The diagnosis' conclusion from the ranked candidates, the best nameable one and the
    held-out reruns (``confirmed``, by effect; None the base refit): the effect named, if its
    reruns confirm its gain, the effects it cannot be told from, and the gaps before and after."""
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
    cosines = signature_cosines(problem, s, best["effect"])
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
