"""Benchmark: campaign throughput with 1 and 2 workers on the same smoke matrix, in one
invocation (a ratio: these machines are noisy), and rfca's own overhead per run (the run's wall
time beyond its two engine processes).

    .venv/bin/python bench/campaign_scaling.py [--campaign campaigns/smoke.toml]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from rfca import campaign, executor


def timed_campaign(camp: campaign.Campaign, workers: int) -> tuple[float, Path]:
    out = Path(tempfile.mkdtemp(prefix=f"rfca-scaling-{workers}-"))
    started = time.time()
    table = executor.run_campaign(camp, out, workers=workers, progress="quiet")
    assert (table["status"] == "done").all(), table[["run_hash", "status", "reason"]]
    return time.time() - started, out


def overhead_per_run(out: Path) -> tuple[float, float]:
    """Mean and max of (run wall time - its engine processes' wall time), seconds."""
    gaps = []
    for result_file in (out / "runs").glob("*/result.json"):
        r = json.loads(result_file.read_text())
        gaps.append(r["wall_time_s"] - r["engine_process_s"])
    return sum(gaps) / len(gaps), max(gaps)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--campaign", default="campaigns/smoke.toml")
    args = parser.parse_args()
    camp = campaign.load(Path(args.campaign))
    camp = campaign.Campaign(**{**camp.__dict__, "after": ()})   # time the runs, not the report
    one, out1 = timed_campaign(camp, 1)
    two, _ = timed_campaign(camp, 2)
    print(f"{len(camp.run_specs())} runs: 1 worker {one:.0f} s, 2 workers {two:.0f} s, "
          f"speed-up {one / two:.2f}x (target >= 1.8x)")
    mean, worst = overhead_per_run(out1)
    print(f"rfca overhead per run beyond the engine : mean "
          f"{mean:.2f} s, max {worst:.2f} s (target < 1 s)")


if __name__ == "__main__":
    main()
