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

This module runs the stages (`Diagnosis`, `observe`: the one caller of `run_specs`, the DEM);
what they compute lives beside it: the problem and its runs (`problem`), the surrogate and the
screen (`surrogate`), each effect's signature and the test's power (`power`), the fits and the
verdict (`fit`), and what is written besides the figure (`summary`).
"""
from __future__ import annotations

import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__, measured, results
from ..campaign import Campaign
from ..engines import get_engine
from ..errors import InputError
from ..executor import RunPool
from ..runspec import RunSpec
from ..workspace import claim_directory, without_nan, write_json_atomic, write_text_atomic
from .fit import candidates, excess_chi2, gap_pct, nameable, verdict
from .power import (ALPHA, POWER, SIZE_OF_INTEREST, absorbed_by_base, detectability,
                    size_strength)
from .problem import Observation, Problem, problem_from
from .summary import RESULT_FILE, TOML_FILE, disagreements, summary_text, with_effect_toml
from .surrogate import (Surrogate, build_surrogate, design_effect,
                        pooled_seed_variance, row_correlation, screen)

STAGES = ("base", "screen", "confirm")
# the parts' names that callers (the command, the power bench, the tests) take from the package
__all__ = ["ALPHA", "POWER", "RESULT_FILE", "SIZE_OF_INTEREST", "STAGES", "TOML_FILE", "Diagnosis",
           "Observation", "Problem", "Surrogate", "absorbed_by_base", "build_surrogate",
           "candidates", "design_effect", "detectability", "excess_chi2", "nameable", "observe",
           "pooled_seed_variance", "problem_from", "row_correlation", "run_specs", "screen",
           "size_strength", "summary_text", "twin_measurements"]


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
            summary = verdict(p, ranked, best, confirmed, surrogate)
            if p.not_tried:   # so that "none" is never read as none of the whole library
                summary["verdict"] += (f" ({len(p.effects)} effects tried; not tried, as the base "
                                       "campaign's [options] cannot take them: "
                                       + ", ".join(r["effect"] for r in p.not_tried) + ")")
            summary["disagreements"], summary["patterns"] = disagreements(p, base.table,
                                                                         surrogate, refit)
        if summary["named_effect"]:
            named = next(c for c in ranked if c["effect"] == summary["named_effect"])
            write_text_atomic(self.out / TOML_FILE, with_effect_toml(p, named["point"]))
            summary["with_effect"] = {"campaign": TOML_FILE, "point": named["point"]}
        summary.update(runs=len(runs), planned_runs=plan, wall_s=time.time() - started,
                       design_effect=surrogate.design_effect,
                       seeds=list(p.seeds), parameters=[q.name for q in p.parameters],
                       effects=[e.name for e in p.effects],
                       effects_not_tried=list(p.not_tried), measured=p.data.provenance(),
                       evidence=p.evidence(),
                       gap_base_pct=gap_pct(base.log_mean - surrogate.target),
                       rfca_version=__version__)
        summary = without_nan(summary)
        write_json_atomic(self.out / RESULT_FILE, summary)
        self.draw(summary)
        # results.csv holds the base campaign's runs: 'rfca report DIR' shows them, the lab
        # comparison and the diagnosis
        from .. import report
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

    def draw(self, summary: dict) -> None:
        """diagnosis.png (report.figures.diagnosis)."""
        from ..report import figures
        fig = figures.diagnosis(summary)
        fig.savefig(self.out / "diagnosis.png", dpi=120)
        figures.plt.close(fig)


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
