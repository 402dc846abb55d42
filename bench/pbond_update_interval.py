"""The parallel bond's update interval: its error and its cost, side by side on the same
specimens. YADE's law checks each bond every step against strengths the deck refreshes from the
bond's moment and overlap every N steps (templates/yade/parallel_bond.py.j2, update_parallel_bonds); this
runs the same parallel-bond UCTs at several N and reports, per N over the seeds, the peak and the
moduli against the smallest N (the reference), the share of the breaks found tensile, and the
loading's wall seconds per 1,000 steps against the cohesive bond's on the same specimens (the
cost ratio of the bond model). With --release (and --genesis-porosity P) the parallel-bond runs
release their contacts at bonding (and are compressed to porosity P first): a released bond
yields instead of breaking until the update that breaks it, a second lag this measures.

    .venv/bin/python bench/pbond_update_interval.py [--profile quick] [-H 0.7] [--seeds 2]
        [--intervals 5,25,100] [--release] [--genesis-porosity P] [--workdir DIR] [--out FILE]
"""
from __future__ import annotations

import argparse
import json
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from rfca import runner, specimen
from rfca.engines import yade
from rfca.materials import ModelOptions
from rfca.runspec import LoadingSpec, RunSpec
from rfca.stages.specimen import prepare_specimen

QUANTITIES = ("peak_MPa", "E_MPa", "E_gauge_MPa")


def loading_cost(run_dir: Path) -> float:
    summary = json.loads((run_dir / "summary.json").read_text())
    return 1000 * summary["loading_wall_s"] / summary["loading_steps"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", default="quick")
    parser.add_argument("-H", type=float, default=0.7)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--intervals", default="5,25,100")
    parser.add_argument("--release", action="store_true", help="contact_release in the "
                        "parallel-bond runs")
    parser.add_argument("--genesis-porosity", type=float, default=0.0,
                        help="genesis_porosity of the parallel-bond runs (0: as compacted)")
    parser.add_argument("--workdir", default=None, help="keep the runs here (a rerun reuses them)")
    parser.add_argument("--out", default=None, help="JSON record (default: print only)")
    args = parser.parse_args()
    intervals = sorted(int(n) for n in args.intervals.split(","))
    seeds = list(range(1, args.seeds + 1))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.workdir or tmp)
        specs = {s: specimen.profile(args.profile).specimen(args.H, seed=s) for s in seeds}
        for s, spec in specs.items():
            prepare_specimen(spec, root / f"specimen-H{args.H}-{s}")

        parallel = ModelOptions(bond_model="parallel", contact_release=args.release,
                                genesis_porosity=args.genesis_porosity)
        variant = ("-release" if args.release else "") + (
            f"-porosity{args.genesis_porosity:g}" if args.genesis_porosity else "")

        def uct(model: str, seed: int, out: Path) -> Path:
            options = parallel if model == "parallel" else ModelOptions(bond_model=model)
            if not (out / "result.json").exists():
                runner.run(RunSpec(specimen=specs[seed], options=options,
                                   loading=LoadingSpec(test="uct", vtk_every=0)),
                           out, specimen_dir=root / f"specimen-H{args.H}-{seed}")
            return out

        rows: dict = {}
        for n in intervals:   # the interval is a deck control: one value per batch of runs
            yade.CONTROLS["pbond_update_interval"] = n
            jobs = [("parallel", s, root / f"uct-parallel{variant}-N{n}-H{args.H}-{s}") for s in seeds]
            if n == intervals[0]:
                jobs += [("cohesive", s, root / f"uct-cohesive-H{args.H}-{s}") for s in seeds]
            with ThreadPoolExecutor(max_workers=2) as pool:   # the two models alternate on the cores
                for (model, s, _), out in zip(jobs, pool.map(lambda job: uct(*job), jobs)):
                    result = json.loads((out / "result.json").read_text())
                    rows[(model, n if model == "parallel" else 0, s)] = {
                        **{q: result[q] for q in QUANTITIES}, "loading_s_per_1000_steps": loading_cost(out),
                        "tensile_break_share": result["n_bonds_broken_tensile"] / max(1, result["n_bonds_broken"])}
                    print(f"done {model} N {n} seed {s}", flush=True)
    ref = intervals[0]
    record = {"profile": args.profile, "H": args.H, "seeds": args.seeds, "intervals": intervals,
              "contact_release": args.release, "genesis_porosity": args.genesis_porosity,
              "per_run": {f"{m}:N{n}:seed{s}": r for (m, n, s), r in rows.items()}, "summary": {}}
    cohesive_cost = np.mean([rows[("cohesive", 0, s)]["loading_s_per_1000_steps"] for s in seeds])
    for n in intervals:
        entry = {f"{q}_gap_to_N{ref}": max(abs(rows[("parallel", n, s)][q] / rows[("parallel", ref, s)][q] - 1)
                                           for s in seeds) for q in QUANTITIES}
        cost = np.mean([rows[("parallel", n, s)]["loading_s_per_1000_steps"] for s in seeds])
        entry["cost_over_cohesive"] = float(cost / cohesive_cost)
        entry["tensile_break_share"] = float(np.mean([rows[("parallel", n, s)]["tensile_break_share"]
                                                      for s in seeds]))
        record["summary"][f"N{n}"] = entry
        print(f"N {n:4d}: " + "  ".join(f"{k} {v:.4f}" for k, v in entry.items()), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(record, indent=1) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
