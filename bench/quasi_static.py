"""Benchmark: what each way of taking fewer loading steps buys, and whether it stays quasi-static
(docs/methods.md, "Fewer steps, certified"). A setting is density scaling D, a fast-start
factor F and optionally the share T of broken bonds that ends the fast start (``D:F`` or ``D:F:T``,
T by default LoadingSpec's). Each setting runs a test (a UCT by default) on the same specimens at
the test's strain rate and at half of it; it is certified when the peak and both moduli (platen
and gauge) agree within 2% on every seed and the inertial number stays below 1e-3. Steps are
reported as ratios to the plain setting 1:1 at the same rate, and the post-peak stop as the share
of steps after the peak. With --campaign, the runs are that campaign's (its profile, material,
options and [loading], the setting's D, F, T and the rate set over them) instead of the default
model's.

    .venv/bin/python bench/quasi_static.py --profile quick -H 0.3 --seeds 3 --settings 1:1,4:1,4:2,2:4:0.02
    .venv/bin/python bench/quasi_static.py --profile paper --specimen DIR --settings 1:1,4:2
    .venv/bin/python bench/quasi_static.py --campaign campaigns/diagnose_quick_confined.toml \
        --test triaxial --sigma3 0.4 -H 0.3 --seeds 2 --settings 2:2
"""
from __future__ import annotations

import argparse
import json
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import pandas as pd

from rfca import campaign, runner, specimen
from rfca.runspec import LoadingSpec, RunSpec

TOLERANCE, INERTIAL_BOUND = 0.02, 1e-3


def one_run(spec: RunSpec, out: Path, cache: Path | None, specimen_dir: Path | None) -> dict:
    result = runner.run(spec, out, specimen_cache=cache, specimen_dir=specimen_dir)
    curve = pd.read_csv(out / "curve.csv")
    at_peak = int(curve["iter"][curve["deviator_MPa"].abs().idxmax()])   # tension: negative
    return {k: result[k] for k in ("peak_MPa", "E_MPa", "E_gauge_MPa", "steps",
                                   "inertial_number_max", "stop_reason", "wall_time_s")} | {
        "steps_after_peak_share": (result["steps"] - at_peak) / result["steps"]}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--campaign", default=None,
                        help="run this campaign's model and loading (its profile; --profile ignored)")
    parser.add_argument("--test", default="uct", choices=("uct", "triaxial", "tension"))
    parser.add_argument("--sigma3", type=float, default=0.0, help="confining stress, MPa (triaxial)")
    parser.add_argument("-H", type=float, default=0.3)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--settings", default="1:1,4:1,4:2,8:2",
                        help="comma-separated density_scaling:fast_rate_factor[:fast_rate_until_broken]")
    parser.add_argument("--specimen", default=None, help="a specimen built beforehand (one seed)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1,
                        help="engine threads of each test (a paper-size twin alone on both cores)")
    parser.add_argument("--out", default=None, help="keep the runs here (default: a temporary dir)")
    parser.add_argument("--json", default=None, help="write the table here")
    args = parser.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="rfca-qs-"))
    until_default = LoadingSpec.fast_rate_until_broken
    settings = [(*(float(x) for x in s.split(":")), until_default)[:3] for s in args.settings.split(",")]
    seeds = [1] if args.specimen else list(range(1, args.seeds + 1))
    base = campaign.load(Path(args.campaign)) if args.campaign else None
    sigma3 = args.sigma3 if args.test == "triaxial" else 0.0

    def plain(seed: int) -> RunSpec:
        """The run at the test's own loading: the campaign's, or the default model's."""
        if base is not None:
            return replace(base.run_spec(args.test, args.H, sigma3, seed), timeout_s=6 * 3600,
                           test_threads=args.threads)
        return RunSpec(specimen=specimen.profile(args.profile).specimen(args.H, seed=seed),
                       loading=LoadingSpec(test=args.test, sigma3_MPa=sigma3),
                       timeout_s=6 * 3600, test_threads=args.threads)

    setting = ["density_scaling", "fast_rate_factor", "fast_rate_until_broken"]
    jobs = {}
    for d, f, t in settings:
        for seed in seeds:
            spec = plain(seed)
            for factor in (1.0, 0.5):
                loading = replace(spec.loading, strain_rate_per_s=spec.loading.strain_rate_per_s * factor,
                                  density_scaling=d, fast_rate_factor=f, fast_rate_until_broken=t)
                jobs[(d, f, t, seed, factor)] = replace(spec, loading=loading)
    cache = None if args.specimen else root / "specimens"
    with ThreadPoolExecutor(max_workers=args.workers) as pool:
        futures = {key: pool.submit(one_run, spec, root / "D{}_F{}_T{}_s{}_r{}".format(*key), cache,
                                    Path(args.specimen) if args.specimen else None)
                   for key, spec in jobs.items()}
        rows = [dict(zip((*setting, "seed", "rate_factor"), key),
                     **future.result()) for key, future in futures.items()]
    table = pd.DataFrame(rows)
    full, half = (table[table["rate_factor"] == r].set_index([*setting, "seed"]) for r in (1.0, 0.5))
    plain = (full.xs((1.0, 1.0, until_default), level=(0, 1, 2))["steps"]
             if (1.0, 1.0, until_default) in settings else None)
    summary = []
    for (d, f, t), group in full.groupby(level=[0, 1, 2]):
        h = half.loc[group.index]
        gaps = {q: float((h[q] / group[q] - 1).abs().max()) for q in ("peak_MPa", "E_MPa", "E_gauge_MPa")}
        row = {"density_scaling": d, "fast_rate_factor": f, "fast_rate_until_broken": t, "steps_mean": float(group["steps"].mean()),
               "steps_ratio_to_plain": (float((group["steps"] / plain.loc[group.index.get_level_values(3)].values).mean())
                                        if plain is not None else None),
               **{f"half_rate_gap_{q}": v for q, v in gaps.items()},
               "inertial_number_max": float(group["inertial_number_max"].max()),
               "steps_after_peak_share": float(group["steps_after_peak_share"].mean()),
               "peak_MPa_mean": float(group["peak_MPa"].mean()),
               "certified": bool(max(gaps.values()) < TOLERANCE
                                 and group["inertial_number_max"].max() < INERTIAL_BOUND)}
        summary.append(row)
        print(f"D={d:g} F={f:g} T={t:g}: {row['steps_mean']:.0f} steps"
              + (f" ({row['steps_ratio_to_plain']:.3f} of plain)" if plain is not None else "")
              + f", half-rate gaps peak {gaps['peak_MPa']:.3f} E {gaps['E_MPa']:.3f} "
              f"E_gauge {gaps['E_gauge_MPa']:.3f}, I_max {row['inertial_number_max']:.1e}, "
              f"{100 * row['steps_after_peak_share']:.0f}% of steps after the peak: "
              + ("certified" if row["certified"] else "NOT certified"))
    if args.json:
        Path(args.json).write_text(json.dumps({"profile": base.profile if base else args.profile,
                                               "campaign": args.campaign, "test": args.test,
                                               "sigma3_MPa": sigma3, "H": args.H, "seeds": seeds,
                                               "tolerance": TOLERANCE, "settings": summary,
                                               "runs": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
