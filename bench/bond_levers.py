"""The levers of strength one at a time, side by side on the same specimens: the bond model
(YADE's cohesive bond against PFC's parallel bond), the bond gap (bonds also between near
neighbours, 1.15, against touching pairs only, 1.0) and the genesis stress (the specimen's
compaction stress, whose tenth the packing is seated at), each alone and together, as UCTs with
Table 3's parameters on every (H, seed) specimen. Reported per lever over the seeds (mean, sample sd):
UCS, E at the platens and at the gauge, the bonded network's coordination number and bonds per
disc, the share of bonds broken in tension, and the loading's wall seconds per 1,000 steps; with
each lever's ratio to the baseline (cohesive, 1.15) and the Welch p of the difference (seeds as
replicates). The runs of both models alternate on the two cores, so the cost column is a ratio on
the same machine state.

    .venv/bin/python bench/bond_levers.py [--profile quick] [-H 0.1 0.7] [--seeds 3]
        [--levers cohesive:1.15,parallel:1.15,cohesive:1.0,parallel:1.0,parallel:1.0:5]
        [--workdir DIR] [--out F]

A lever is bond_model:bond_gap_factor[:compaction_stress_MPa][:release][:porosity=P]: the
profile's compaction stress if left out; `release` sets contact_release (the parallel bond's
contacts stress-free at bonding) and `porosity=P` the genesis_porosity (the packing compressed
to P before bonding), e.g. parallel:1.0:release:porosity=0.1.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from dataclasses import dataclass, replace
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from rfca import runner, specimen
from rfca.analysis import contacts, study
from rfca.materials import ModelOptions
from rfca.runspec import LoadingSpec, RunSpec
from rfca.stages.specimen import prepare_specimen


@dataclass(frozen=True)
class Lever:
    """One setting of the levers: the bond model and gap, the genesis stress (None: the
    profile's), the contacts' release and the genesis porosity (0: as compacted)."""

    model: str
    gap: float
    stress: float | None = None
    release: bool = False
    porosity: float = 0.0

    def options(self) -> ModelOptions:
        return ModelOptions(bond_model=self.model, bond_gap_factor=self.gap,
                            contact_release=self.release, genesis_porosity=self.porosity)

QUANTITIES = ("porosity", "porosity_at_bonding", "locked_in_MPa", "peak_MPa", "E_MPa", "E_gauge_MPa", "coordination_number",
              "coordination_at_0.5MPa", "floater_share", "bonds_per_disc", "tensile_break_share",
              "loading_s_per_1000_steps")


def measure(run_dir: Path) -> dict:
    """The compared quantities of one finished UCT."""
    result = json.loads((run_dir / "result.json").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    network = study.run_statistics(run_dir)[0].set_index("label").loc["bonded"]
    breaks = pd.read_csv(run_dir / "cracks.csv")
    n_discs = len(pd.read_csv(run_dir / "particles.csv"))
    evolution = study.run_statistics(run_dir)[0].set_index("label")
    at_half = (float(evolution.loc["s0.5MPa", "coordination_number"])
               if "s0.5MPa" in evolution.index else float("nan"))   # a specimen weaker than 0.5 MPa
    built = json.loads((run_dir / "specimen" / "specimen.json").read_text())
    bonded = pd.read_csv(run_dir / "contacts_bonded.csv")
    area_mm2 = summary["width_m"] * summary["height_m"] * 1e6
    thickness_mm = json.loads((run_dir / "spec.json").read_text())["material"]["thickness_mm"]
    return {"porosity": built["porosity"],
            "porosity_at_bonding": summary.get("porosity_at_bonding", float("nan")),
            "locked_in_MPa": contacts.mean_contact_stress_MPa(bonded, area_mm2, thickness_mm),
            "peak_MPa": result["peak_MPa"], "E_MPa": result["E_MPa"],
            "E_gauge_MPa": result["E_gauge_MPa"],
            "coordination_number": float(network["coordination_number"]),
            "coordination_at_0.5MPa": at_half,
            "floater_share": contacts.floaters(bonded, n_discs) / n_discs,
            "bonds_per_disc": summary["n_bonds_initial"] / n_discs,
            "tensile_break_share": float((breaks["mode"] == "tensile").mean()) if len(breaks) else 0.0,
            "loading_s_per_1000_steps": 1000 * summary["loading_wall_s"] / summary["loading_steps"]}


def lever(text: str) -> Lever:
    model, gap, *rest = text.split(":")
    fields: dict = {}
    for token in rest:
        if token == "release":
            fields["release"] = True
        elif token.startswith("porosity="):
            fields["porosity"] = float(token.split("=", 1)[1])
        else:
            fields["stress"] = float(token)
    return Lever(model, float(gap), **fields)


def name(lv: Lever) -> str:
    return (f"{lv.model}:{lv.gap}" + (f":{lv.stress:g}MPa" if lv.stress is not None else "")
            + (":release" if lv.release else "") + (f":porosity={lv.porosity:g}" if lv.porosity else ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", default="quick")
    parser.add_argument("-H", type=float, nargs="+", default=[0.1, 0.7])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--levers", default="cohesive:1.15,parallel:1.15,cohesive:1.0,parallel:1.0",
                        help="bond_model:bond_gap_factor, comma-separated; the first is the baseline")
    parser.add_argument("--workdir", default=None, help="keep the runs here (a rerun reuses them)")
    parser.add_argument("--out", default=None, help="JSON record (default: print only)")
    args = parser.parse_args()
    levers = [lever(t) for t in args.levers.split(",")]
    seeds = range(1, args.seeds + 1)
    stresses = sorted({lv.stress for lv in levers}, key=lambda x: (x is not None, x or 0))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.workdir or tmp)

        def specimen_dir(h: float, s: int, stress: float | None) -> Path:
            return root / (f"specimen-H{h}-{s}" + (f"-{stress:g}MPa" if stress is not None else ""))

        specs = {}
        for h in args.H:
            for s in seeds:
                for stress in stresses:
                    spec = specimen.profile(args.profile).specimen(h, seed=s)
                    specs[(h, s, stress)] = spec if stress is None else replace(
                        spec, compaction_stress_MPa=stress)
                    prepare_specimen(specs[(h, s, stress)], specimen_dir(h, s, stress))
        runs = {(lv, h, s): RunSpec(specimen=specs[(h, s, lv.stress)], options=lv.options(),
                                    loading=LoadingSpec(test="uct", vtk_every=0))
                for h in args.H for s in seeds for lv in levers}

        def one(key):
            lv, h, s = key
            out = root / f"uct-{name(lv).replace(':', '-')}-H{h}-{s}"
            if not (out / "result.json").exists():
                runner.run(runs[key], out, specimen_dir=specimen_dir(h, s, lv.stress))
            print(f"done {name(lv)} H {h} seed {s}", flush=True)
            return key, measure(out)

        with ThreadPoolExecutor(max_workers=2) as pool:
            rows = dict(pool.map(one, runs))
    record = {"profile": args.profile, "H": args.H, "seeds": args.seeds,
              "levers": [name(lv) for lv in levers],
              "per_run": {f"{name(lv)}:H{h}:seed{s}": row for (lv, h, s), row in rows.items()},
              "summary": {}}
    base = levers[0]
    for h in args.H:
        for lv in levers:
            entry = {}
            for q in QUANTITIES:
                # a quantity a run could not give (no modulus fit, no 0.5 MPa reached) is NaN
                v = np.array([rows[(lv, h, s)][q] for s in seeds], dtype=float)
                b = np.array([rows[(base, h, s)][q] for s in seeds], dtype=float)
                entry[q] = {"mean": float(np.nanmean(v)),
                            "sd": float(np.nanstd(v, ddof=1)) if np.isfinite(v).sum() > 1 else None,
                            "over_baseline": float(np.nanmean(v) / np.nanmean(b)) if np.nanmean(b) else None,
                            "welch_p": float(stats.ttest_ind(v, b, equal_var=False, nan_policy="omit").pvalue)
                            if len(v) > 1 and lv != base else None}
            record["summary"][f"{name(lv)}:H{h}"] = entry
            print(f"H {h} {name(lv):22s}: " + "  ".join(
                f"{q} {entry[q]['mean']:.4g}+-{entry[q]['sd'] or 0:.2g} (x{entry[q]['over_baseline'] or 0:.2f}"
                + (f", p {entry[q]['welch_p']:.3f})" if entry[q]['welch_p'] is not None else ")")
                for q in QUANTITIES), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(record, indent=1) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
