"""What a diagnosis writes beside its runs, besides its figure: the disagreement map of
diagnosis.json, with_effect.toml, and the diagnosis in a few lines."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .. import __version__, measured
from ..campaign import measured_campaign_toml, numeric_parameter
from ..effects import refusal_text
from .problem import POROSITY_SLOPE_KEY, Problem
from .surrogate import Surrogate

SIGNIFICANT_P = 0.05      # a disagreement row stands out from the noise below this p-value
RESULT_FILE, TOML_FILE = "diagnosis.json", "with_effect.toml"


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


def with_effect_toml(problem: Problem, point: dict) -> str:
    """with_effect.toml: the base campaign with the effect and base parameters of ``point``."""
    sections: dict[str, dict] = {}
    for name, value in point["parameters"].items():
        sections.setdefault(numeric_parameter(name), {})[name] = value
    effect = next(e for e in problem.effects if e.name == point["effect"])
    sections.setdefault("options", {}).update(effect.override(point["effect_value"],
                                                              problem.base.options))
    header = (f"# Diagnosed by rfca {__version__} (rfca diagnose; diagnosis.json beside this "
              f"file):\n# the base campaign with {effect.name} and the base parameters fitted "
              "with it, run at every measured condition and seed.\n")
    return measured_campaign_toml(problem.base, problem.data, problem.seeds, sections,
                                  f"{problem.base.name}-{effect.name}", "measured.csv", header)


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
    lines += [f"  {r['effect']} {refusal_text(r)}" for r in summary.get("effects_not_tried", [])]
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
