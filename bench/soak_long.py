"""Soak benchmark of the long commands: `rfca diagnose` or `rfca calibrate` killed (kill -9 of its
whole process group) at random moments and rerun, round after round, each round in a fresh
directory, its final diagnosis.json or calibration.json compared with an uninterrupted run's
(wall times and the specimens each evaluation built left out: they record how the work went).
With --disk it also runs the uninterrupted one with every file kept (--keep-runs all) and prints
the disk both took, with whether their result files are equal.

    .venv/bin/python bench/soak_long.py diagnose [--rounds 10] [--kills 1] [--disk] [--seed S]
    .venv/bin/python bench/soak_long.py calibrate [--rounds 3] [--kills 2]

With --root DIR a rerun reuses DIR's uninterrupted run; --first-round K numbers the rounds from
K (each round's directory is new), so a soak taken in parts adds rounds to the same comparison.

The diagnosis is tests/soak.py's `diagnosis_setting` (tiny uniaxial tests at three H, two seeds,
one effect); the calibration is the twin of tests/engine/test_calibration_runs.py (tiny, H = 0.3,
two seeds, the bond modulus and tensile strength, 5% tolerance, at most 6 evaluations). A kill
lands at a uniformly random moment of the uninterrupted run's duration after each launch.
"""
from __future__ import annotations

import argparse
import random
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # tests.soak, from a checkout

from rfca import campaign, executor              # noqa: E402
from rfca import measured as rfca_measured       # noqa: E402
from rfca.workspace import disk_bytes            # noqa: E402
from tests import soak                           # noqa: E402

TWIN = soak.ROOT / "campaigns" / "twin_tiny.toml"
TWIN_TRUTH = {"bond_modulus_MPa": 600.0, "bond_tensile_strength_MPa": 0.5}
RESULT = {"diagnose": "diagnosis.json", "calibrate": "calibration.json"}


def calibration_setting(root: Path) -> list[str]:
    """The twin calibration's measured data in ``root``; `rfca calibrate` without --out."""
    measured = root / "measured.csv"
    if not measured.exists():
        base = campaign.load(TWIN)
        truth = replace(base.with_values(TWIN_TRUTH), seeds=(1, 2))
        table = executor.run_campaign(truth, root / "truth", progress="quiet",
                                      specimen_cache=root / "truth-specimens")
        rfca_measured.from_results(table, ("peak_MPa", "E_gauge_MPa")).to_csv(measured, index=False)
    return [str(soak.BIN / "rfca"), "calibrate", "--measured", str(measured), "--campaign",
            str(TWIN), "--seeds", "2", "--tolerance", "0.05", "--budget", "6"]


def timed(argv: list[str]) -> float:
    started = time.monotonic()
    done = subprocess.run(argv, capture_output=True, text=True)
    if done.returncode not in (0, 1):   # calibrate: 1 when not converged within the budget
        raise RuntimeError(f"{' '.join(argv)} failed:\n{done.stderr[-3000:]}")
    return time.monotonic() - started


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("command", choices=sorted(RESULT))
    parser.add_argument("--rounds", type=int, default=10, help="killed runs of the command")
    parser.add_argument("--kills", type=int, default=1, help="kills per round")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--root", default=None, help="working directory (default: a new one)")
    parser.add_argument("--first-round", type=int, default=1,
                        help="number of the first round (a soak continued in DIR)")
    parser.add_argument("--disk", action="store_true", help="also run it uninterrupted with "
                        "--keep-runs all and compare the disk and the result")
    args = parser.parse_args()
    seed = random.randrange(10**6) if args.seed is None else args.seed
    rng = random.Random(seed)
    root = Path(args.root or tempfile.mkdtemp(prefix=f"rfca-soak-{args.command}-")).resolve()
    root.mkdir(parents=True, exist_ok=True)
    argv = (soak.diagnosis_setting if args.command == "diagnose" else calibration_setting)(root)
    result = RESULT[args.command]
    clean = root / "clean"
    # the kills land within the uninterrupted run's duration: kept, since a rerun only resumes it
    took_file = root / "uninterrupted_s.txt"
    took = timed([*argv, "--out", str(clean)])
    if took_file.exists():
        took = float(took_file.read_text())
    took_file.write_text(f"{took}\n")
    print(f"{args.command}: seed {seed}, in {root}; uninterrupted: {took:.0f} s, runs "
          f"{disk_bytes(clean / 'runs') / 1e6:.1f} MB, in all {disk_bytes(clean) / 1e6:.1f} MB",
          flush=True)
    if args.disk:
        every = root / "clean-keep-all"
        timed([*argv, "--out", str(every), "--keep-runs", "all"])
        runs = len(list((every / "runs").iterdir()))
        print(f"with every file kept: runs {disk_bytes(every / 'runs') / 1e6:.1f} MB "
              f"({disk_bytes(every / 'runs') / runs / 1e6:.2f} MB a run over {runs} runs), in all "
              f"{disk_bytes(every) / 1e6:.1f} MB; {disk_bytes(every) / disk_bytes(clean):.1f} "
              f"times the default's; {result} "
              f"{'equal' if not soak.differing_keys(clean / result, every / result) else 'DIFFERS'}",
              flush=True)
    equal = 0
    for _ in range((args.first_round - 1) * args.kills):   # the earlier rounds' draws
        rng.uniform(0.0, took)
    for r in range(args.first_round - 1, args.first_round - 1 + args.rounds):
        out = root / f"killed-{r}"
        if out.exists():
            raise SystemExit(f"{out} exists: start at a later --first-round")
        delays = [rng.uniform(0.0, took) for _ in range(args.kills)]
        landed, final = soak.killed_and_rerun([*argv, "--out", str(out)], out, delays)
        differs = (soak.differing_keys(clean / result, out / result) if (out / result).is_file()
                   else ["no " + result])
        equal += not differs
        print(f"round {r + 1}: kills after {', '.join(f'{d:.1f}' for d in delays)} s, "
              f"{len(landed)} landed; rerun exit {final.returncode}; "
              + ("equal" if not differs else f"DIFFERS in {differs}"), flush=True)
    print(f"{equal} of {args.rounds} killed-and-rerun {args.command} runs equal the uninterrupted "
          "one")


if __name__ == "__main__":
    main()
