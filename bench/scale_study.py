"""What a smaller specimen keeps of the paper's: UCS, E at the platens and at the gauge, porosity
(the whole specimen's, and its interior's, 5 mm in from every side) and the coordination number at 0.5 MPa against the specimen's width and the fines' diameter
factor (the fine-to-coarse size ratio is 9.4 at factor 1, the paper's Table 3 sizes), at several
H, seeds as replicates, beside the paper-size runs given as references (archives or run
directories).

Every specimen is the paper's recipe scaled: width w, height 2 w, Table 3's coarse sizes, fine
diameters times the factor, Eq. 2-3 counts at the paper's porosity 0.072 (a packing that jams
looser stands taller), 8 layers, packed by LIGGGHTS as the paper-size ones are; UCTs with Table 3's
parameters, the bond model and genesis of the given ``[options]``, and the loading of
campaigns/paper_uct_parallel.toml (density scaling 2, fast start x2), so that the references and
the small specimens differ in size alone.

    .venv/bin/python bench/scale_study.py [--widths 16 25] [--fine-factors 3 2 1.5]
        [-H 0.1 0.4 0.7] [--seeds 3] [--bond-model parallel] [--release]
        [--genesis-porosity P] [--workers 1] [--specimen-cache DIR] [--compare-with F.json]
        [--reference DIR ...] [--workdir DIR] [--out F.json] [--figure F.png]

Runs go cheapest first; with ``--workdir`` a rerun reuses the finished ones, so an interrupted
study resumes, and ``--finished-only`` records those finished so far without running more.
Differences are tested against the seeds' scatter (Welch's t): each group against the narrowest
width and the lowest H at its other settings, and with ``--compare-with`` against the same group
of another study's record. Per (width, factor, H): the seed mean, sample sd and n of each quantity, and its
ratio to the reference at that H where one is given.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats
from scipy.spatial import cKDTree

from rfca import archive, runner, specimen
from rfca.analysis import contacts
from rfca.materials import ModelOptions
from rfca.runspec import LoadingSpec, RunSpec

QUANTITIES = ("peak_MPa", "E_MPa", "E_gauge_MPa", "porosity", "porosity_interior",
              "coordination_at_0.5MPa", "n_particles", "height_mm")
COMPARED = ("peak_MPa", "E_MPa", "E_gauge_MPa", "coordination_at_0.5MPa")   # tested over seeds
INTERIOR_MARGIN_MM = 5.0   # two coarse diameters: the interior leaves out the skin along every side
PAPER = specimen.profile("paper")


def spec_for(width_mm: float, factor: float, h: float, seed: int) -> specimen.SpecimenSpec:
    """The paper's specimen recipe at width ``width_mm`` with fines ``factor`` times Table 3's."""
    fine = tuple(round(d * factor, 6) for d in specimen.PAPER_FINE_DIAMETER_MM)
    return PAPER.specimen(h, seed=seed, width_mm=width_mm, height_mm=2.0 * width_mm,
                          fine_diameter_mm=fine)


def interior_porosity(particles: pd.DataFrame, margin_mm: float = INTERIOR_MARGIN_MM,
                      grid: int = 400) -> float:
    """The void share of the specimen's interior, ``margin_mm`` in from each side, on a grid of
    sample points (grid points along the height, proportionally fewer across)."""
    x, y, r = (particles[c].to_numpy() * 1e3 for c in ("x_m", "y_m", "r_m"))
    lo, hi = np.array([(x - r).min(), (y - r).min()]), np.array([(x + r).max(), (y + r).max()])
    ny = grid
    nx = max(int(grid * (hi[0] - lo[0] - 2 * margin_mm) / (hi[1] - lo[1] - 2 * margin_mm)), 1)
    gx, gy = np.meshgrid(np.linspace(lo[0] + margin_mm, hi[0] - margin_mm, nx),
                         np.linspace(lo[1] + margin_mm, hi[1] - margin_mm, ny))
    points = np.c_[gx.ravel(), gy.ravel()]
    near = cKDTree(np.c_[x, y]).query_ball_point(points, r.max())
    solid = [any((x[j] - px) ** 2 + (y[j] - py) ** 2 <= r[j] ** 2 for j in js)
             for (px, py), js in zip(points, near)]
    return 1.0 - float(np.mean(solid))


def _table(run_dir: Path, name: str) -> Path | None:
    """A run's table, or its archive's gzipped copy; None when the run has neither."""
    return next((p for p in (run_dir / name, run_dir / f"{name}.gz") if p.exists()), None)


def measure(run_dir: Path) -> dict:
    """The compared quantities of one finished UCT, from a run directory or its archive."""
    result = json.loads((run_dir / "result.json").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    at_half = _table(run_dir, "contacts_s0.5MPa.csv")   # none if weaker than 0.5 MPa
    return {"peak_MPa": result["peak_MPa"], "E_MPa": result["E_MPa"],
            "E_gauge_MPa": result["E_gauge_MPa"], "porosity": result["porosity"],
            "porosity_interior": interior_porosity(pd.read_csv(_table(run_dir, "particles.csv"))),
            "coordination_at_0.5MPa": (contacts.coordination_number(pd.read_csv(at_half),
                                                                    result["n_particles"])
                                       if at_half else float("nan")),
            "n_particles": result["n_particles"], "height_mm": summary["height_m"] * 1e3}


def reference_points(path: Path, scratch: Path) -> list[tuple[float, dict]]:
    """(H, quantities) of each paper-size reference run: a run directory, or every run of a set
    of archived runs (a .tar.xz file, rfca.archive), restored into ``scratch``."""
    runs = [path]
    if path.name.endswith(archive.SUFFIX):
        runs = []
        for run_hash, members in archive.read(path).items():
            archive.restore_members(members, scratch / run_hash)
            runs.append(scratch / run_hash)
    return [(float(json.loads((r / "result.json").read_text())["fine_fraction"]), measure(r))
            for r in runs]


def summarise(rows: dict, references: dict[float, dict]) -> dict:
    """Seed statistics per (width, factor, H), with the ratio to the reference at that H."""
    groups: dict[tuple, list[dict]] = {}
    for (w, f, h, _), row in rows.items():
        groups.setdefault((w, f, h), []).append(row)
    out = {}
    for (w, f, h), group in sorted(groups.items()):
        entry = {}
        for q in QUANTITIES:
            v = np.array([r[q] for r in group], dtype=float)
            ok = v[np.isfinite(v)]
            mean = float(ok.mean()) if len(ok) else float("nan")
            ref = references.get(h, {}).get(q)
            entry[q] = {"mean": mean, "sd": float(ok.std(ddof=1)) if len(ok) > 1 else None,
                        "n": int(len(ok)),
                        "over_paper_size": mean / ref if ref else None}
        out[f"w{w:g}:f{f:g}:H{h:g}"] = {"width_mm": w, "fine_factor": f, "H": h, **entry}
    # differences tested against the seeds' scatter: each group against the narrowest width and
    # against the lowest H run with it, Welch's t on the seeds
    for (w, f, h), group in groups.items():
        entry = out[f"w{w:g}:f{f:g}:H{h:g}"]
        w0 = min(k[0] for k in groups if k[1:] == (f, h))
        h0 = min(k[2] for k in groups if k[:2] == (w, f))
        for label, other in ((f"welch_p_vs_width_{w0:g}", (w0, f, h)),
                             (f"welch_p_vs_H_{h0:g}", (w, f, h0))):
            if other != (w, f, h):
                entry[label] = {q: welch_p(group, groups[other], q) for q in COMPARED}
    return out


def welch_p(a: list[dict], b: list[dict], q: str) -> float | None:
    """Welch's t-test p of quantity ``q`` between two groups of seeds (None below 2 each)."""
    x, y = (np.array([r[q] for r in g], dtype=float) for g in (a, b))
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    return (float(stats.ttest_ind(x, y, equal_var=False).pvalue)
            if len(x) > 1 and len(y) > 1 else None)


def against_record(rows: dict, record: dict) -> dict:
    """Welch's p of each group against the same (width, factor, H) in another study's record
    (its per-run values), e.g. a denser genesis against the packings as packed."""
    theirs: dict[str, list[dict]] = {}
    for key, row in record["per_run"].items():
        theirs.setdefault(key.rsplit(":seed", 1)[0], []).append(row)
    ours: dict[str, list[dict]] = {}
    for (w, f, h, _), row in rows.items():
        ours.setdefault(f"w{w:g}:f{f:g}:H{h:g}", []).append(row)
    return {label: {q: welch_p(group, theirs[label], q) for q in COMPARED}
            for label, group in ours.items() if label in theirs}


def figure(summary: dict, references: dict[float, dict], path: Path) -> None:
    """UCS, E (platens, gauge) and coordination against width, a line per (factor, H)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    panels = (("peak_MPa", "UCS (MPa)"), ("E_MPa", "E at the platens (MPa)"),
              ("E_gauge_MPa", "E at the gauge (MPa)"), ("coordination_at_0.5MPa",
                                                          "coordination at 0.5 MPa"))
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), sharex=True)
    hs = sorted({e["H"] for e in summary.values()} | set(references))
    colours = {h: plt.cm.viridis(i / max(len(hs) - 1, 1)) for i, h in enumerate(hs)}
    factors = sorted({e["fine_factor"] for e in summary.values()})
    markers = dict(zip(factors, "osD^v"))
    for ax, (q, label) in zip(axes.flat, panels):
        for f in factors:
            for h in hs:
                pts = sorted((e["width_mm"], e[q]["mean"], e[q]["sd"] or 0.0)
                             for e in summary.values() if e["fine_factor"] == f and e["H"] == h)
                if pts:
                    w, m, sd = map(np.array, zip(*pts))
                    ax.errorbar(w, m, yerr=sd, marker=markers[f], color=colours[h], capsize=3,
                                label=f"H {h:g}, fines x{f:g}", alpha=0.85)
        for h, ref in references.items():
            ax.plot([50.0], [ref[q]], marker="*", markersize=14, color=colours[h],
                    markeredgecolor="k", linestyle="none", label=f"H {h:g}, paper size")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("specimen width (mm; height 2 x width)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle("Scale study: seed mean +- sd against the paper-size runs (stars)")
    fig.tight_layout(rect=(0, 0.12, 1, 0.96))
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--widths", type=float, nargs="+", default=[16.0, 25.0])
    parser.add_argument("--fine-factors", type=float, nargs="+", default=[3.0, 2.0, 1.5])
    parser.add_argument("-H", type=float, nargs="+", default=[0.1, 0.4, 0.7])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--bond-model", default="parallel", choices=["cohesive", "parallel"])
    parser.add_argument("--release", action="store_true",
                        help="contact_release: the parallel bond's contacts stress-free at bonding")
    parser.add_argument("--genesis-porosity", type=float, default=0.0,
                        help="compress each packing to this porosity before bonding (0: as packed)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--compare-with", default=None,
                        help="another study's JSON record: Welch p of each group against its own")
    parser.add_argument("--reference", nargs="*", default=[],
                        help="paper-size runs to compare with: run directories, or sets of "
                        "archived runs (.tar.xz)")
    parser.add_argument("--workdir", default=None, help="keep the runs here (a rerun reuses them)")
    parser.add_argument("--specimen-cache", default=None,
                        help="packings shared with other studies (default: WORKDIR/specimens)")
    parser.add_argument("--finished-only", action="store_true",
                        help="run nothing: record the runs of --workdir that have finished")
    parser.add_argument("--out", default=None, help="JSON record (default: print only)")
    parser.add_argument("--figure", default=None, help="PNG of the study")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        references = dict(point for p in args.reference
                          for point in reference_points(Path(p), Path(scratch)))
    options = ModelOptions(bond_model=args.bond_model, contact_release=args.release,
                           genesis_porosity=args.genesis_porosity)
    loading = LoadingSpec(test="uct", vtk_every=0, density_scaling=2.0, fast_rate_factor=2.0)
    keys = [(w, f, h, s) for w in args.widths for f in args.fine_factors for h in args.H
            for s in range(1, args.seeds + 1)]
    # cheapest first: the cost of a UCT grows with its discs over the fines' diameter (timestep)
    keys.sort(key=lambda k: sum(specimen.particle_counts(spec_for(*k))) / k[1])
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.workdir or tmp)
        cache = Path(args.specimen_cache) if args.specimen_cache else root / "specimens"
        done: dict = {}

        def one(key):
            w, f, h, s = key
            out = root / "uct-w{:g}-f{:g}-H{:g}-{}".format(*key)
            spec = RunSpec(specimen=spec_for(w, f, h, s), options=options, loading=loading,
                           timeout_s=43200)
            if not (out / "result.json").exists():
                runner.run(spec, out, specimen_cache=cache)
            done[key] = measure(out)
            print(f"done {len(done)}/{len(keys)}: width {w:g} mm, fines x{f:g}, H {h:g}, seed {s}: "
                  f"UCS {done[key]['peak_MPa']:.3f} MPa, E {done[key]['E_MPa']:.0f} MPa",
                  flush=True)
            return key, done[key]

        if args.finished_only:
            keys = [k for k in keys if (root / "uct-w{:g}-f{:g}-H{:g}-{}".format(*k)
                                        / "result.json").exists()]
        with ThreadPoolExecutor(max_workers=args.workers) as pool:
            rows = dict(pool.map(one, keys))
    summary = summarise(rows, references)
    for label, e in summary.items():
        print(label + ": " + "  ".join(
            f"{q} {e[q]['mean']:.4g}+-{e[q]['sd'] or 0:.2g}"
            + (f" (x{e[q]['over_paper_size']:.2f})" if e[q]["over_paper_size"] else "")
            for q in QUANTITIES), flush=True)
    record = {"finished_only": args.finished_only, "bond_model": args.bond_model, "contact_release": args.release,
              "genesis_porosity": args.genesis_porosity, "loading": "density scaling 2, fast start x2",
              "packer": "liggghts", "seeds": args.seeds,
              "references": {f"H{h:g}": ref for h, ref in references.items()},
              "per_run": {f"w{w:g}:f{f:g}:H{h:g}:seed{s}": row for (w, f, h, s), row in rows.items()},
              "summary": summary}
    if args.compare_with:
        record["welch_p_vs_record"] = {
            "record": Path(args.compare_with).name,
            "groups": against_record(rows, json.loads(Path(args.compare_with).read_text()))}
    if args.out:
        Path(args.out).write_text(json.dumps(record, indent=1) + "\n")
        print(f"wrote {args.out}")
    if args.figure:
        figure(summary, references, Path(args.figure))
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
