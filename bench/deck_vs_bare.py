"""Benchmark: particle-steps per second of rfca's generated UCT deck against a bare YADE script
with the same discs, bonds and engines, run side by side in one invocation (ratio, not seconds:
these machines are noisy). Also reports steps and wall time of the run itself.

    .venv/bin/python bench/deck_vs_bare.py [--profile quick] [--repeats 2]
    .venv/bin/python bench/deck_vs_bare.py --profile paper --specimen DIR --max-strain 2e-4

A paper-size specimen (28,000-64,000 discs, built beforehand with ``rfca specimen``) is loaded only
to ``--max-strain``: the stepping rate is what is compared, not the test's outcome.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import tempfile
import time
from pathlib import Path

from rfca import runner, specimen
from rfca.engines.yade import Yade
from rfca.runspec import LoadingSpec, RunSpec

HERE = Path(__file__).resolve().parent


def deck_rate(run_dir: Path) -> tuple[float, dict]:
    """Re-run the rendered deck by hand, as a user would, and time its loading loop."""
    engine = Yade()
    argv = engine.argv(engine.profile(), "uct.py")
    t0 = time.time()
    subprocess.run(argv, cwd=run_dir, check=True, capture_output=True)
    wall = time.time() - t0
    summary = json.loads((run_dir / "summary.json").read_text())
    result = json.loads((run_dir / "result.json").read_text())
    n = result["n_particles"]
    return n * summary["steps"] / summary["wall_time_s"], {"steps": summary["steps"],
                                                         "deck_wall_s": summary["wall_time_s"],
                                                         "process_wall_s": wall, "n": n}


def bare_rate(run_dir: Path, steps: int) -> float:
    engine = Yade()
    (run_dir / "bare_uct.py").write_text((HERE / "bare_uct.py").read_text())
    out = subprocess.run(engine.argv(engine.profile(), "bare_uct.py") + [str(steps)], cwd=run_dir,
                         check=True, capture_output=True, text=True).stdout
    r = json.loads(re.search(r"BARE_RESULT (.*)", out).group(1))
    return r["n_particles"] * r["steps"] / r["seconds"]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("-H", type=float, default=0.3)
    parser.add_argument("--packer", default=None, choices=specimen.PACKERS)
    parser.add_argument("--specimen", default=None, help="a specimen directory built beforehand")
    parser.add_argument("--max-strain", type=float, default=None,
                        help="stop the loading at this axial strain (large specimens)")
    args = parser.parse_args()
    run_dir = Path(tempfile.mkdtemp(prefix="rfca-bench-")) / "uct"
    packer = {"packer": args.packer} if args.packer else {}
    stop = {"max_axial_strain": args.max_strain} if args.max_strain else {}
    spec = RunSpec(specimen=specimen.profile(args.profile).specimen(args.H, **packer),
                   loading=LoadingSpec(test="uct", **stop))
    t0 = time.time()
    result = runner.run(spec, run_dir, specimen_dir=Path(args.specimen) if args.specimen else None)
    print(f"{args.profile} UCT H={args.H}: {result['steps']} loading steps, run wall time "
          f"{result['wall_time_s']:.1f} s (specimen and test), E = {result['E_MPa']:.0f} MPa, "
          f"peak = {result['peak_MPa']:.2f} MPa, {result['n_particles']} discs")
    ratios = []
    for _ in range(args.repeats):
        deck, info = deck_rate(run_dir)
        bare = bare_rate(run_dir, info["steps"])
        ratios.append(deck / bare)
        print(f"deck {deck / 1e6:.3f} M particle-steps/s, bare {bare / 1e6:.3f} M particle-steps/s, "
              f"ratio {deck / bare:.3f}")
    print(f"ratio deck / bare (median of {len(ratios)}): {sorted(ratios)[len(ratios) // 2]:.3f} "
          f"(target >= 0.9); total bench time {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
