"""The bonded network a genesis gives, from a packing alone (no engine): the packing compressed
affinely to each porosity (radii kept, about its centre, porosity in the box of the discs' extent,
as the test decks' genesis_porosity does before bonding), then per bond gap factor g the pairs
closer than g (R1 + R2): bonds per disc, the bonded coordination number 2 N_b / N and the share
of discs with fewer than 3 bonds; and the mean and largest overlap the compression leaves, over
R1 + R2. It chose the paper campaigns' bond gap: the gap at which the bonded coordination is
PFC2D's reported one (4.05 at H = 0.1).

    .venv/bin/python bench/genesis_coordination.py PACKING_CSV [--porosity 0.072]
        [--gaps 1.0,1.01,...,1.15] [--out FILE]

PACKING_CSV is a specimen's packing.csv (x_m, y_m, r_m), e.g. one of a specimen cache.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import brentq
from scipy.spatial import cKDTree


def box_porosity(xy: np.ndarray, r: np.ndarray) -> float:
    width = (xy[:, 0] + r).max() - (xy[:, 0] - r).min()
    height = (xy[:, 1] + r).max() - (xy[:, 1] - r).min()
    return float(1.0 - (np.pi * r ** 2).sum() / (width * height))


def compressed(xy: np.ndarray, r: np.ndarray, porosity: float) -> np.ndarray:
    """The centres scaled about their mean so that the box porosity is ``porosity``."""
    centre = xy.mean(axis=0)
    beta = brentq(lambda b: box_porosity(centre + b * (xy - centre), r) - porosity, 0.5, 1.5,
                  xtol=1e-12)
    return centre + beta * (xy - centre)


def network(xy: np.ndarray, r: np.ndarray, gaps: list[float]) -> dict:
    tree = cKDTree(xy)
    pairs = np.array(sorted(tree.query_pairs(2.0 * r.max() * max(gaps))))
    distance = np.linalg.norm(xy[pairs[:, 0]] - xy[pairs[:, 1]], axis=1)
    reach = r[pairs[:, 0]] + r[pairs[:, 1]]
    touching = distance < reach
    overlap = 1.0 - distance[touching] / reach[touching]
    n = len(r)
    rows = {}
    for g in gaps:
        bonded = pairs[distance < g * reach]
        per_disc = np.bincount(bonded.ravel(), minlength=n)
        rows[f"{g:g}"] = {"bonds_per_disc": len(bonded) / n, "coordination": 2.0 * len(bonded) / n,
                          "under_3_share": float(np.mean(per_disc < 3))}
    return {"porosity": box_porosity(xy, r), "mean_overlap": float(overlap.mean()),
            "max_overlap": float(overlap.max()), "gaps": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("packing", type=Path)
    parser.add_argument("--porosity", type=float, nargs="*", default=[0.072],
                        help="porosities to compress to (besides the packing's own)")
    parser.add_argument("--gaps", default=",".join(f"{g:.2f}" for g in np.arange(1.0, 1.151, 0.01)))
    parser.add_argument("--out", default=None, help="JSON record (default: print only)")
    args = parser.parse_args()
    packing = pd.read_csv(args.packing)
    xy, r = packing[["x_m", "y_m"]].to_numpy(), packing["r_m"].to_numpy()
    gaps = [float(g) for g in args.gaps.split(",")]
    record = {"packing": args.packing.name, "discs": len(r), "states": []}
    for porosity in [None, *args.porosity]:
        state = network(xy if porosity is None else compressed(xy, r, porosity), r, gaps)
        record["states"].append(state)
        print(f"porosity {state['porosity']:.4f} (overlap mean {state['mean_overlap']:.4f}, "
              f"max {state['max_overlap']:.4f} of R1 + R2)")
        for g, row in state["gaps"].items():
            print(f"  gap {g:>5s}: bonds/disc {row['bonds_per_disc']:.2f}, coordination "
                  f"{row['coordination']:.2f}, fewer than 3 bonds {row['under_3_share']:.2f}")
    if args.out:
        Path(args.out).write_text(json.dumps(record, indent=1) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
