"""What a diagnosis is: the base campaign, the measured data, the base parameters refitted with
every effect, the effects tried and the seeds (`Problem`, checked by `problem_from` before any
engine starts), the runs each of its points needs, and one evaluated point (`Observation`)."""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .. import archive, measured
from ..calibrate import Parameter, parameters_from, positive
from ..campaign import Campaign
from ..effects import Effect, refusal_text, select
from ..engines import get_engine
from ..errors import InputError
from ..runspec import RunSpec

SCREEN_STEP = 0.15        # a base parameter's screening step in its unit coordinate
POROSITY_SLOPE_KEY = "porosity_slope_per_H"   # the knob measured densities speak of


@dataclass(frozen=True)
class Problem:
    """What a diagnosis is: the base campaign, the measurements, the base parameters refitted
    with every effect, the effects tried, the seeds, and the groups held out in turn."""

    base: Campaign
    data: measured.Measured
    parameters: tuple[Parameter, ...]
    effects: tuple[Effect, ...]
    seeds: tuple[int, ...]
    # the library's effects a default diagnosis leaves out: the base's [options] cannot take them
    # (Effect.refusal: the effect, the reason and the settings that admit it)
    not_tried: tuple[dict, ...] = ()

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


def problem_from(measured_path: Path, base: Campaign, effects: str | None, params: list[str] | None,
                 seeds: int, conversion: measured.Conversion | None = None) -> Problem:
    """Check every input of a diagnosis before any engine starts."""
    from .. import validate
    seeds = validate.number("--seeds", seeds, 2, 50, integer=True)
    data = measured.read(measured_path, conversion)
    positive(data, "a diagnosis compares relative gaps")
    parameters = parameters_from(params, base, data)
    chosen = select(effects)
    refused = [r for r in (e.refusal(base.options) for e in chosen) if r]
    if effects is not None and refused:   # asked for by name: refused before any run
        r = refused[0]
        raise InputError("--effects", r["effect"], f"effects the base campaign's [options] can "
                         f"take: with {r['effect']} there, {r['reason']}; set it in the base "
                         f"campaign or leave {r['effect']} out of --effects")
    # by default, every effect the base can take
    chosen = tuple(e for e in chosen if e.name not in {r["effect"] for r in refused})
    if not chosen:
        raise InputError("--effects", "every effect", "an effect the base campaign's [options] "
                         "can take: " + "; ".join(f"{r['effect']} {refusal_text(r)}"
                                                      for r in refused))
    keys = {k for e in chosen for k in e.keys}
    clash = [q.name for q in parameters if q.name in keys]
    if clash:
        raise InputError("--param", ", ".join(clash), "base parameters other than the keys of "
                         "the effects tried")
    problem = Problem(base, data, tuple(parameters), chosen, tuple(range(1, seeds + 1)),
                      tuple(refused))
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
