"""LIGGGHTS against YADE as the packer of the same specimens, side by side in one invocation: each
seed's specimen is packed by both engines one after the other (one core each, so the build times
are a ratio on the same machine state), then both packings get the same YADE UCT. Reported per
packer over the seeds (mean, sample sd): porosity, coordination number and contact-type shares of
the bonded specimen, UCT peak and E (platen and gauge), and the packing's engine seconds; with
the Welch p-value of each difference, seeds as replicates.

    .venv/bin/python bench/packers.py [--profile quick] [-H 0.3] [--seeds 3] [--out FILE]
"""
from __future__ import annotations

import argparse
import json
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from scipy import stats

from rfca import runner, specimen
from rfca.analysis import study
from rfca.runspec import LoadingSpec, RunSpec
from rfca.stages.specimen import prepare_specimen

PACKERS = ("yade", "liggghts")
QUANTITIES = ("porosity", "coordination_number", "share_type_I", "share_type_II",
              "share_type_III", "peak_MPa", "E_MPa", "E_gauge_MPa", "packing_engine_s")


def measure(run_dir: Path) -> dict:
    """The compared quantities of one run (the contact network at bonding)."""
    result = json.loads((run_dir / "result.json").read_text())
    built = json.loads((run_dir / "specimen" / "specimen.json").read_text())
    network = study.run_statistics(run_dir)[0].set_index("label").loc["bonded"]
    return {"porosity": built["porosity"], "coordination_number": float(network["coordination_number"]),
            **{f"share_type_{t}": float(network[f"share_type_{t}"]) for t in ("I", "II", "III")},
            "peak_MPa": result["peak_MPa"], "E_MPa": result["E_MPa"],
            "E_gauge_MPa": result["E_gauge_MPa"], "packing_engine_s": built["engine_process_s"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", default="quick")
    parser.add_argument("-H", type=float, default=0.3)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", default=None, help="JSON record (default: print only)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        specs = {(packer, seed): specimen.profile(args.profile).specimen(args.H, seed=seed, packer=packer)
                 for seed in range(1, args.seeds + 1) for packer in PACKERS}
        for (packer, seed), spec in specs.items():   # one build at a time: clean times
            prepare_specimen(spec, root / f"specimen-{packer}-{seed}")
            print(f"packed seed {seed} with {packer}", flush=True)
        with ThreadPoolExecutor(max_workers=2) as pool:
            list(pool.map(lambda key: runner.run(
                RunSpec(specimen=specs[key], loading=LoadingSpec(test="uct", vtk_every=0)),
                root / f"uct-{key[0]}-{key[1]}", specimen_dir=root / f"specimen-{key[0]}-{key[1]}"),
                specs))
        rows = {key: measure(root / f"uct-{key[0]}-{key[1]}") for key in specs}
    record = {"profile": args.profile, "H": args.H, "seeds": args.seeds, "per_seed": {
        f"{packer}-{seed}": row for (packer, seed), row in rows.items()}, "summary": {}}
    for q in QUANTITIES:
        values = {p: np.array([rows[(p, s)][q] for s in range(1, args.seeds + 1)]) for p in PACKERS}
        record["summary"][q] = {
            **{p: {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if len(v) > 1 else None}
               for p, v in values.items()},
            "liggghts_over_yade": float(values["liggghts"].mean() / values["yade"].mean()),
            "welch_p": float(stats.ttest_ind(values["liggghts"], values["yade"], equal_var=False).pvalue)
            if args.seeds > 1 else None}
        s = record["summary"][q]
        print(f"{q:22s} yade {s['yade']['mean']:.4g} +- {s['yade']['sd'] or 0:.2g}   liggghts "
              f"{s['liggghts']['mean']:.4g} +- {s['liggghts']['sd'] or 0:.2g}   ratio "
              f"{s['liggghts_over_yade']:.3f}   p {s['welch_p']}")
    if args.out:
        Path(args.out).write_text(json.dumps(record, indent=1) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
