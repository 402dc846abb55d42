"""Paper-size against `quick` against the laboratory: UCS and E by H, one figure and one table.

    .venv/bin/rfca campaign campaigns/paper_uct.toml --out DIR --archive docs/paper-uct/archive --restore-only
    .venv/bin/python scripts/paper_vs_quick.py --paper DIR --out docs/paper-uct/paper_vs_quick

The paper row is read from a campaign directory (restored from its committed archive, as above),
the `quick` row from a results table (default: the committed quick example, seed 1), the
measurements and their H conversion from the paper campaign file: both rows go through the one
comparison the report uses (rfca.measured.compare).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from rfca import campaign, measured  # noqa: E402
from rfca.report import figures  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--paper", required=True, help="the paper row's campaign directory")
    parser.add_argument("--quick", default=str(ROOT / "docs" / "example-quick" / "results.csv"))
    parser.add_argument("--campaign", default=str(ROOT / "campaigns" / "paper_uct.toml"))
    parser.add_argument("--out", required=True, help="path prefix of the .png and .csv written")
    args = parser.parse_args()
    camp = campaign.load(Path(args.campaign))
    data = measured.read(camp.lab_data, camp.lab_conversion)
    rows = {"paper": pd.read_csv(Path(args.paper) / "results.csv"), "quick": pd.read_csv(args.quick)}
    compared = {name: measured.compare(table[table["test"] == "uct"], data)
                for name, table in rows.items()}
    fig = figures.lab_comparison(compared["paper"], {"quick": compared["quick"]}, label="paper")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out.with_suffix(".png"), dpi=150, bbox_inches="tight")
    table = pd.concat([c.assign(profile=name) for name, c in compared.items()])
    table.to_csv(out.with_suffix(".csv"), index=False)
    print(table[["profile", "quantity", "H_measured", "measured", "sim_mean", "n_sim", "gap_pct"]]
          .to_string(index=False))


if __name__ == "__main__":
    main()
