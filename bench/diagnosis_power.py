"""Benchmark: how often `rfca diagnose` names a hidden effect, how often it names one that is not
there, and how much the held-out gap shrinks, on a twin problem: by default the tiny one (3 H, 4
seeds, UCT + tension + triaxial at 0.4 MPa; campaigns/diagnose_tiny.toml), with --base
campaigns/diagnose_quick.toml --seeds 8 the quick one (3 H, 8 seeds, UCT + tension, the
laboratory case's calibrated parallel-bond model).

Two parts, in one invocation:

* First, a power curve from the first trial's real screen (its truth runs, then the base and
  screening runs its diagnosis reuses): the surrogate's signatures and the DEM's own seed
  scatter make synthetic measurements at effect sizes that move the most affected quantity by
  5-40%; each is diagnosed on the surrogate (no reruns: the confirmation is what the DEM trials
  add), many times, so rates have small errors. With --predict-seeds, the analytic power the
  same screen would give at more seeds a side.
* Then the DEM trials: for each case (a hidden effect and value, or none) "measured" data made
  by rfca on its own K seeds (101 + K * trial onwards, never the diagnosis' 1..K) plus 3% noise,
  then a whole diagnosis with real confirmation reruns. The first trial runs from nothing; the
  others reuse its screening runs (content-addressed, hard-linked), so each costs its truth runs
  and its held-out reruns. With --powered-repeats N, the cases given are followed by N trials of
  each effect whose analytic power at 20% reaches 0.9, hidden at its 20% size, and N of the base
  model: the trials the naming-rate and false-positive figures are read from.

    .venv/bin/python bench/diagnosis_power.py --out DIR [--base CAMPAIGN --seeds K]
                                              [--cases fine_bond_strength=0.6,none,...]
                                              [--synthetic-trials 100] [--sizes 0.05,0.1,...]
                                              [--predict-seeds 16,32] [--powered-repeats 1]
                                              [--archive FILE.tar.xz] [--causes]
                                              [--specimens per_run] [--rows]

A rerun with the same DIR continues where it stopped: it keeps a power curve made with the same
arguments, and adds cases given after the done ones. With --archive every finished run (truth,
screen, reruns) is kept small in ARCHIVE and restored from there, so that on a fresh machine a
twin longer than the machine's life reruns only what no archive holds.
Writes DIR/diagnosis_power.json and prints a summary (README "Diagnosis" quotes it);
``--table DIR/diagnosis_power.json`` prints its power table as docs/validation/diagnosis.md gives it.
With --causes, on a DIR whose power curve is made, it writes DIR/power_causes.json instead of
running trials: what holds the power down (power_causes) and the power that independent rows,
more seeds or a smaller base refit are predicted to give. With --specimens per_run every test
of the twin (truth and simulation) runs on a packing of its own, so its rows are independent
as a laboratory's are: what --causes predicts, measured. With --rows it writes
DIR/specimen_rows.json from the base runs alone: the correlation of one specimen's rows and the
design effect, without the screen.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from rfca import archive as rfca_archive, campaign, diagnose, effects
from rfca.executor import RunPool

BASE = Path(__file__).resolve().parents[1] / "campaigns" / "diagnose_tiny.toml"
QUANTITIES = ("peak_MPa", "E_gauge_MPa")
NOISE = 0.03
DEFAULT_CASES = "fine_bond_strength=0.6,none,fine_stiffness=0.7,density_by_H=-0.1"
SIZES = (0.05, 0.1, 0.2, 0.3, 0.4)   # the largest relative change of any measured quantity


def truth_seeds(trial: int, k: int) -> tuple[int, ...]:
    return tuple(range(101 + k * trial, 101 + k * (trial + 1)))


def with_specimens(base: campaign.Campaign, sharing: str) -> campaign.Campaign:
    """``base`` read again from its TOML with ``[campaign] specimens = sharing``: the files a
    diagnosis writes from it (rfca.campaign.measured_campaign_toml) then say so too."""
    import tomllib
    import tomli_w
    data = tomllib.loads(base.source)
    data["campaign"]["specimens"] = sharing
    return campaign.parse(data, where=base.name, source=tomli_w.dumps(data))


def measure(root: Path, base: campaign.Campaign, case: str, trial: int, k: int,
            archive: Path | None = None) -> Path:
    """A trial's "measured" data (its truth runs, content-addressed: a rerun reads them)."""
    name, _, value = case.partition("=")
    options = base.options if name == "none" else effects.effect(name).options(float(value),
                                                                               base.options)
    with RunPool(layout="analysis", archive=archive) as pool:   # as a diagnosis keeps its runs
        data = diagnose.twin_measurements(replace(base, options=options), truth_seeds(trial, k),
                                          QUANTITIES, NOISE, 7 + trial, root / "truth", pool,
                                          root / "specimens")
    path = root / f"measured-{trial}.csv"
    data.to_csv(path, index=False)
    return path


def dem_trial(root: Path, base: campaign.Campaign, case: str, trial: int, k: int,
              archive: Path | None = None) -> dict:
    name = case.partition("=")[0]
    seeds = truth_seeds(trial, k)
    path = measure(root, base, case, trial, k, archive)
    out = root / f"trial-{trial}"
    first = root / "trial-0" / "runs"
    # trial 0's screen, linked; on a fresh machine without it the diagnosis restores its runs
    # from the archive
    if trial and not out.exists() and first.is_dir():
        shutil.copytree(first, out / "runs", copy_function=os.link)
    problem = diagnose.problem_from(path, base, None, None, k)
    started = time.time()
    s = diagnose.Diagnosis(problem, out, root / "specimens").run(archive=archive)
    return {"case": case, "trial": trial, "truth_seeds": list(seeds),
            "named": s["named_effect"], "not_separable_from": s["not_separable_from"],
            "verdict": s["verdict"], "gap_before_pct": s["gap_before"],
            "gap_after_pct": s["gap_after"], "gap_shrink": s.get("gap_shrink"),
            "gap_excess_shrink": s.get("gap_excess_shrink"),
            "chi2_excess_before": s.get("chi2_excess_before"),
            "chi2_excess_shrink": s.get("chi2_excess_shrink"),
            "runs": s["runs"], "wall_s": time.time() - started,
            "correct": (s["named_effect"] is None) if name == "none"
            else name in (s["named_effect"], *s["not_separable_from"]),
            "named_exactly": s["named_effect"] == (None if name == "none" else name)}


def hidden_strength(s, e: effects.Effect, col: int, size: float) -> float | None:
    """The strength of a hidden ``e`` that moves the most affected quantity by ``size``: of the
    two signs, one whose value is physically plausible (a diagnosis names only those), else one
    in the fit's bounds; None if neither sign is in the bounds."""
    t = diagnose.size_strength(s, col, size)
    lo, hi = s.bounds_of(col)
    inside = [x for x in (t, -t) if lo <= x <= hi]
    plausible = [x for x in inside
                 if e.implausible(e.at_strength(x * e.strength(e.probe))) is None]
    return (plausible or inside or [None])[0]


def noise_at(seed_var: np.ndarray, k: int) -> np.ndarray:
    """Each row's noise variance at ``k`` seeds a side: both sides' seed scatter and the 3%."""
    return 2 * seed_var / k + NOISE**2


def first_screen(root: Path, base: campaign.Campaign, k: int, archive: Path | None = None,
                 screen: bool = True):
    """The first trial's problem, base observation and surrogate (None without ``screen``).
    The base and screening runs are made here if missing, kept as a diagnosis keeps them: its
    trial 0 reuses them."""
    problem = diagnose.problem_from(root / "measured-0.csv", base, None, None, k)
    with RunPool(layout="analysis", report_runs=problem.report_runs(), archive=archive) as pool:
        def obs(point, rows=None, tests=None, seeds=None):
            return diagnose.observe(problem, point, root / "trial-0", pool, root / "specimens",
                                    rows, tests, seeds)
        b = obs(problem.base_point())
        return problem, b, diagnose.screen(problem, b, obs) if screen else None


def specimen_rows(problem: diagnose.Problem, b: diagnose.Observation) -> dict:
    """The correlation over the seeds of each pair of rows measured at one H (pooled over H),
    and the design effect it gives: what sharing one packing between a seed's tests does."""
    corr = diagnose.row_correlation(problem, b.log_values)
    t = problem.table
    kinds = [f"{r.test} {r.sigma3_MPa:g} MPa {r.quantity}" for r in t.itertuples()]
    at_h = t["fine_fraction"].to_numpy()
    pairs = {}
    for i in range(len(kinds)):
        for j in range(i + 1, len(kinds)):
            if at_h[i] == at_h[j]:
                pairs.setdefault(f"{kinds[i]} ~ {kinds[j]}", []).append(corr[i, j])
    return {"design_effect": diagnose.design_effect(problem, corr),
            "row_correlation": {pair: float(np.mean(v)) for pair, v in pairs.items()}}


def without_parameter(problem: diagnose.Problem, s: diagnose.Surrogate, name: str):
    """The problem and surrogate with base parameter ``name`` left out of the refit."""
    j = [p.name for p in problem.parameters].index(name)
    keep = [i for i in range(s.A.shape[1]) if i != j]
    return (replace(problem, parameters=tuple(p for p in problem.parameters if p.name != name)),
            replace(s, A=s.A[:, keep], var_a=s.var_a[:, keep],
                    columns=[s.columns[i] for i in keep],
                    bounds=(s.bounds[0][keep], s.bounds[1][keep]),
                    priors={i - (i > j): v for i, v in s.priors.items() if i != j}))


def power_causes(root: Path, base: campaign.Campaign, k: int, predict: tuple[int, ...] = (),
                 archive: Path | None = None) -> dict:
    """What holds the power at 20% down, on the first trial's screen: the row correlation of
    one specimen's tests (and the design effect it gives), the share of each effect's signature
    a base refit absorbs, and the analytic power at 20% predicted with the rows independent
    (every test on its own specimens), at K and ``predict`` seeds a side, with all the base
    parameters and with each left out. Predictions on the surrogate, not runs."""
    problem, b, s = first_screen(root, base, k, archive)
    seed_var = diagnose.pooled_seed_variance(problem, b.log_values)
    size = diagnose.SIZE_OF_INTEREST

    def power(prob, sur) -> dict[str, float]:
        return {n: v["power"][f"{size:g}"] for n, v in diagnose.detectability(prob, sur, (size,)).items()}

    variants = {None: (problem, s), **{p.name: without_parameter(problem, s, p.name)
                                       for p in problem.parameters}}
    predicted = [{"seeds": kk, "refit_without": left_out,
                  "power": power(prob, replace(sur, correlation=None, design_effect=1.0,
                                               noise=noise_at(seed_var, kk)))}
                 for left_out, (prob, sur) in variants.items() for kk in (k, *predict)]
    return {**specimen_rows(problem, b),
            "absorbed_by_base": diagnose.absorbed_by_base(problem, s),
            "power_as_run": power(problem, s), "power_predicted": predicted}


def power_curve(root: Path, base: campaign.Campaign, trials: int, k: int,
                sizes: tuple[float, ...] = SIZES, predict: tuple[int, ...] = (),
                archive: Path | None = None) -> dict:
    """Synthetic twins on the first trial's real screen (see the module docstring); with
    ``predict``, the analytic power the same screen would give at those seeds a side (each row's
    noise 2 x its seed variance / K + the measurement's: a prediction, not a run)."""
    problem, b, s = first_screen(root, base, k, archive)
    seed_var = diagnose.pooled_seed_variance(problem, b.log_values)
    # a synthetic measurement's noise against the simulated mean: both sides' seeds, correlated
    # as the rows of one specimen are (the DEM's own estimate), and the 3%, independent
    sd = np.sqrt(2 * seed_var / k)
    noise_factor = np.linalg.cholesky(s.correlation * np.outer(sd, sd)
                                      + np.eye(len(sd)) * (NOISE**2 + 1e-12))
    rng = np.random.default_rng(0)
    n_par = len(problem.parameters)
    analytic = diagnose.detectability(problem, s, sizes)
    predicted = {f"{kk}": {name: v["power"] for name, v in diagnose.detectability(
        problem, replace(s, noise=noise_at(seed_var, kk)), sizes).items()}
        for kk in predict}
    curve = {}
    for j, e in enumerate([None, *problem.effects]):
        col = np.zeros(len(sd)) if e is None else s.A[:, n_par + j - 1]
        for size in ([0.0] if e is None else sizes):
            t = 0.0 if e is None else hidden_strength(s, e, n_par + j - 1, size)
            if t is None:
                continue
            named = []
            for _ in range(trials):
                target = s.base + col * t + noise_factor @ rng.standard_normal(len(sd))
                ranked = diagnose.candidates(problem, replace(s, target=target))
                best = next((c for c in ranked[1:] if diagnose.nameable(c)), None)
                named.append(best["effect"] if best else None)
            key = "none" if e is None else f"{e.name}@{size:g}"
            right = None if e is None else e.name
            curve[key] = {"effect": right, "size": size, "strength": float(t),
                          "value": None if e is None else e.at_strength(t * e.strength(e.probe)),
                          "named_rate": float(np.mean([n == right for n in named])),
                          "wrong_rate": float(np.mean([n not in (None, right) for n in named])),
                          "trials": trials,
                          # the likelihood-ratio test's power on the surrogate (an upper bound)
                          "analytic_power": None if e is None
                          else analytic[e.name]["power"][f"{size:g}"]}
            print(key, curve[key], flush=True)
    t = problem.table   # the seed scatter the curve rests on, as the docs quote it
    scatter = {f"{test} {sigma3:g} MPa {quantity}": float(np.sqrt(seed_var[idx[0]]))
               for (test, sigma3, quantity), idx
               in t.groupby(["test", "sigma3_MPa", "quantity"]).indices.items()}
    return {"curve": curve, "detectability": analytic, "predicted_at_seeds": predicted,
            "seed_sd_log": scatter, "not_tried": list(problem.not_tried)}


def table(record: dict) -> str:
    """The power table of a record, in markdown: per effect and size the rate named correctly in
    the synthetic trials (in brackets the analytic power), the smallest size named with 90%
    power, the noise variance reduction 90% at 20% needs, and the predicted power at 20% at more
    seeds a side; then the false positives and the seed scatter."""
    pc = record["power_curve"]
    sizes = pc.get("arguments", {}).get("sizes") or sorted(
        {c["size"] for c in pc["curve"].values() if c["effect"]})
    size = f"{diagnose.SIZE_OF_INTEREST:g}"
    predicted = pc.get("predicted_at_seeds", {})
    head = (["effect", *(f"{100 * x:g}%" for x in sizes), "smallest size named with 90% power",
             f"noise variance reduction for 90% at {100 * float(size):g}%"]
            + [f"{100 * float(size):g}% at {k} seeds" for k in predicted])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, d in pc["detectability"].items():
        cells = []
        for x in sizes:
            c = pc["curve"].get(f"{name}@{x:g}")
            cells.append("beyond range" if c is None
                         else f"{c['named_rate']:.2f} ({c['analytic_power']:.2f})")
        smallest = d["detectable_size"]
        cells.append("-" if smallest is None else f"{100 * smallest:.0f}%"
                     + ("" if d["detectable_within_range"] else " (beyond range)"))
        reduction = d["noise_reduction_needed"]
        cells.append("-" if reduction is None else f"{reduction:.1f}x")
        cells += [f"{predicted[k][name][size]:.2f}" for k in predicted]
        lines.append("| " + " | ".join([name, *cells]) + " |")
    for r in pc.get("not_tried", []):   # left out of the default set: its base cannot take it
        lines.append(f"| {r['effect']} | {effects.refusal_text(r)} |"
                     + " |" * (len(head) - 2))
    none = pc["curve"]["none"]
    lines.append(f"\nFalse positives on no-effect synthetic data: "
                 f"{round(none['wrong_rate'] * none['trials'])} of {none['trials']} "
                 f"({none['wrong_rate']:.2f}).")
    if "seed_sd_log" in pc:
        lines.append("Seed scatter (sd of the log, pooled over H): " + ", ".join(
            f"{row} {sd:.3f}" for row, sd in pc["seed_sd_log"].items()) + ".")
    return "\n".join(lines)


def rows_line(c: dict) -> str:
    """The design effect and the strongest row correlations of a specimen_rows record."""
    strongest = sorted(c["row_correlation"].items(), key=lambda x: -abs(x[1]))[:6]
    return (f"Design effect {c['design_effect']:.2f}; strongest row correlations of one "
            "specimen (pooled over H): " + ", ".join(f"{p} {r:.2f}" for p, r in strongest) + ".")


def causes_table(c: dict) -> str:
    """The power causes (power_causes), in markdown: the design effect and the
    strongest row correlations, then per effect (columns) the share of its signature the base
    refit absorbs and the power at 20% as run and as predicted (rows)."""
    lines = [rows_line(c), ""]
    names = list(c["power_as_run"])
    # every seed count with the whole refit; a smaller refit at the most seeds only
    most = max(p["seeds"] for p in c["power_predicted"])
    rows = {"absorbed by the base refit": c["absorbed_by_base"],
            "power at 20%, as run": c["power_as_run"],
            **{f"independent rows, {p['seeds']} seeds"
               + (f", the refit without {p['refit_without']}" if p["refit_without"] else ""):
               p["power"] for p in c["power_predicted"]
               if p["refit_without"] is None or p["seeds"] == most}}
    lines += ["| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    lines += ["| " + " | ".join([label, *(f"{r[n]:.2f}" for n in names)]) + " |"
              for label, r in rows.items()]
    return "\n".join(lines)


def powered_cases(curve: dict, repeats: int) -> list[str]:
    """The trials the naming-rate figure needs: ``repeats`` times, each effect whose analytic
    power at diagnose.SIZE_OF_INTEREST reaches diagnose.POWER hidden at that size (the power
    curve's value for it), then the base model itself."""
    size = f"{diagnose.SIZE_OF_INTEREST:g}"
    powered = [f"{name}={curve['curve'][f'{name}@{size}']['value']:.4g}"
               for name, d in curve["detectability"].items()
               if d["power"].get(size, 0.0) >= diagnose.POWER and f"{name}@{size}" in curve["curve"]]
    return [*powered, "none"] * repeats


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", help="the twin's directory (created or continued)")
    parser.add_argument("--table", metavar="RECORD", default=None,
                        help="print the power table of a diagnosis_power.json in markdown, and "
                        "run nothing")
    parser.add_argument("--base", default=str(BASE), help="the twin's base campaign")
    parser.add_argument("--seeds", type=int, default=4,
                        help="seeds a side: the diagnosis' 1..K and each trial's truth")
    parser.add_argument("--cases", default=DEFAULT_CASES)
    parser.add_argument("--synthetic-trials", type=int, default=100)
    parser.add_argument("--sizes", default=",".join(f"{x:g}" for x in SIZES),
                        help="effect sizes of the power curve: relative changes of the most "
                        "affected quantity")
    parser.add_argument("--predict-seeds", default="",
                        help="seeds a side (comma-separated) to predict the analytic power at "
                        "from the same screen, e.g. 16,32")
    parser.add_argument("--powered-repeats", type=int, default=0,
                        help="after --cases, this many trials of each effect whose analytic "
                        "power at 20%% is at least 0.9, hidden at the 20%% size, and as many "
                        "of the base model (no effect)")
    parser.add_argument("--causes", action="store_true",
                        help="on a twin whose power curve is made: what holds its power down "
                        "(row correlation, the base refit's absorption, the power predicted with "
                        "independent rows and fewer base parameters) into DIR/power_causes.json; "
                        "runs no trial")
    parser.add_argument("--rows", action="store_true",
                        help="the row correlation of one specimen's tests and the design effect, "
                        "from the base runs alone (no screen), into DIR/specimen_rows.json; "
                        "runs no trial")
    parser.add_argument("--specimens", choices=campaign.SPECIMEN_SHARING, default=None,
                        help="the base campaign's [campaign] specimens, set over its file's "
                        "(per_run: every test on a packing of its own, its rows independent)")
    parser.add_argument("--archive", default=None,
                        help="a .tar.xz file: keep every finished run small in it and restore from it "
                        "(rfca.archive)")
    args = parser.parse_args()
    if args.table:
        print(table(json.loads(Path(args.table).read_text())))
        return
    if not args.out:
        parser.error("--out DIR is needed (or --table RECORD)")
    archive = rfca_archive.check_path("--archive", args.archive) if args.archive else None
    root = Path(args.out).resolve()
    root.mkdir(parents=True, exist_ok=True)
    base = campaign.load(Path(args.base))
    if args.specimens:
        base = with_specimens(base, args.specimens)
    record_path = root / "diagnosis_power.json"
    record = json.loads(record_path.read_text()) if record_path.exists() else {"dem_trials": []}
    if record.get("seeds", args.seeds) != args.seeds:
        parser.error(f"--seeds {args.seeds}: {root} holds trials on {record['seeds']} seeds a side")
    # a record without the key was made on shared specimens
    made_on = record.get("specimens", "shared" if "seeds" in record else base.specimens)
    if made_on != base.specimens:
        parser.error(f"--specimens {base.specimens}: {root} holds trials on {made_on} specimens")
    record.update(base=str(args.base), seeds=args.seeds)
    if base.specimens != "shared":
        record["specimens"] = base.specimens
    # the power curve first, from the first trial's screen (the runs its diagnosis reuses): it
    # says what the trials can show before they are run
    cases = args.cases.split(",")
    sizes = tuple(float(x) for x in args.sizes.split(","))
    predict = tuple(int(x) for x in args.predict_seeds.split(",") if x)
    asked = {"first_case": cases[0], "synthetic_trials": args.synthetic_trials,
             "sizes": list(sizes), "predict_seeds": list(predict)}
    if args.rows:
        if not (root / "measured-0.csv").exists():   # the first trial's conditions
            measure(root, base, cases[0], 0, args.seeds, archive)
        problem, b, _ = first_screen(root, base, args.seeds, archive, screen=False)
        rows = specimen_rows(problem, b)
        (root / "specimen_rows.json").write_text(json.dumps(rows, indent=1))
        print(rows_line(rows))
        return
    if args.causes:
        if "power_curve" not in record:
            parser.error(f"--causes: {record_path} holds no power curve yet; make it first")
        causes = power_causes(root, base, args.seeds, predict, archive)
        (root / "power_causes.json").write_text(json.dumps(causes, indent=1))
        print(causes_table(causes))
        return
    # a curve made with the same arguments is kept: its synthetic trials take tens of minutes
    if record.get("power_curve", {}).get("arguments") != asked:
        measure(root, base, cases[0], 0, args.seeds, archive)
        record["power_curve"] = {"arguments": asked,
                                 **power_curve(root, base, args.synthetic_trials, args.seeds,
                                               sizes, predict, archive)}
        record_path.write_text(json.dumps(record, indent=1))
    cases += powered_cases(record["power_curve"], args.powered_repeats)
    done = {t["trial"]: t["case"] for t in record["dem_trials"]}
    for trial, case in enumerate(cases):
        if trial in done and done[trial] != case:
            parser.error(f"trial {trial} in {record_path} is {done[trial]}, not {case}: "
                         "give the cases it was run with first")
        if trial not in done:   # a rerun continues where it stopped
            record["dem_trials"].append(dem_trial(root, base, case, trial, args.seeds, archive))
            record_path.write_text(json.dumps(record, indent=1))
        print(record["dem_trials"][trial], flush=True)


if __name__ == "__main__":
    main()
