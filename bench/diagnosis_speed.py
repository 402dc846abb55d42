"""Benchmark: the diagnosis' surrogate fits, rfca's bounded least-squares method against scipy's
default (trf), in one invocation. The screen is the unit tests' analytic stand-in for the DEM
(tests/unit/test_diagnose.py: campaigns/diagnose_tiny.toml, 4 seeds, every effect), no engine;
each call of `diagnose.candidates` fits the base refit and every effect on all rows and on
every held-out fold, on synthetic targets from the screen's own signatures and noise (what
bench/diagnosis_power.py's synthetic trials do thousands of times).

    .venv/bin/python bench/diagnosis_speed.py [--calls 20]

Prints the seconds a call for each method, their ratio, the largest difference between the two
methods' chi-squares and whether they name the same effect (candidates of equal score may
swap places: their fits differ in the last digits).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from rfca import campaign, diagnose   # noqa: E402
from tests.unit import test_diagnose as stand_in   # noqa: E402


def screen(root: Path) -> tuple[diagnose.Problem, diagnose.Surrogate]:
    """The stand-in's screen of a no-effect twin."""
    diagnose.run_specs = stand_in.fake_run_specs   # the stand-in, not the engine
    base = campaign.load(stand_in.BASE)
    problem = diagnose.problem_from(stand_in.twin_file(root, base, {}, 0), base, None, None, 4)

    def obs(point, rows=None, tests=None, seeds=None):
        return diagnose.observe(problem, point, root / "d", None, root / "specimens", rows,
                                tests, seeds)
    return problem, diagnose.screen(problem, obs(problem.base_point()), obs)


def named(ranked: list[dict]) -> str | None:
    """The effect a diagnosis would name from these candidates (as the power bench reads them)."""
    return next((c["effect"] for c in ranked[1:] if diagnose.nameable(c)), None)


def timed(problem, s, targets, method: str) -> tuple[float, list[list[dict]]]:
    diagnose.surrogate.LSQ_METHOD = method   # where the fits read it
    started = time.perf_counter()
    ranked = [diagnose.candidates(problem, replace(s, target=t)) for t in targets]
    return (time.perf_counter() - started) / len(targets), ranked


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--calls", type=int, default=20)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        problem, s = screen(Path(tmp))
    rng = np.random.default_rng(0)
    targets = [s.base + np.sqrt(s.noise) * rng.standard_normal(len(s.base))
               for _ in range(args.calls)]
    chosen = diagnose.LSQ_METHOD
    baseline, a = timed(problem, s, targets, "trf")
    ours, b = timed(problem, s, targets, chosen)
    diff = max(abs(ca["chi2"] - cb["chi2"]) for ra, rb in zip(a, b) for ca, cb in zip(ra, rb))
    same = all(named(ra) == named(rb) for ra, rb in zip(a, b))
    print(f"candidates: trf {baseline:.3f} s a call, {chosen} {ours:.3f} s "
          f"(ratio {ours / baseline:.3f}, {args.calls} calls); largest difference of a chi-square "
          f"{diff:.2e}; the same name in every call: {same}")


if __name__ == "__main__":
    main()
