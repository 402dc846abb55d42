"""rfca calibrate on real tiny YADE runs: a twin calibration (the "measurements" made by rfca with
known parameters on the same specimens) recovers them within the tolerance their seeds' scatter
allows; specimens are built once for the whole calibration; the calibrated campaign reuses its
runs; a killed calibration resumes to the same answer."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from rfca import calibrate, campaign, executor, results
from rfca import measured as rfca_measured
from tests.conftest import fewer_steps_toml, load_with_fewer_steps, requires_yade

pytestmark = [pytest.mark.engine, requires_yade]

BASE = Path(__file__).resolve().parents[2] / "campaigns" / "twin_tiny.toml"
TRUTH = {"bond_modulus_MPa": 600.0, "bond_tensile_strength_MPa": 0.5}
SEEDS = 2


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    root = tmp_path_factory.mktemp("calibration")
    base = load_with_fewer_steps(BASE)
    truth = replace(base.with_values(TRUTH), seeds=tuple(range(1, SEEDS + 1)))
    table = executor.run_campaign(truth, root / "truth", progress="quiet",
                                  specimen_cache=root / "specimens")
    assert (table["status"] == "done").all()
    measured = root / "measured.csv"
    rfca_measured.from_results(table, ("peak_MPa", "E_gauge_MPa")).to_csv(measured, index=False)
    # no --tolerance: each target's is its measured std over its value, here the twin's seed
    # scatter (seen: peak 25%, gauge E 6.4% on seeds 1 and 2). A tiny UCT's peak is chaotic in
    # the parameters: a point 0.3% from the truth peaked 30% off it, so a tolerance below that
    # scatter would be met only on a lucky path, and the path differs between machines.
    problem = calibrate.problem_from(measured, base, None, None, SEEDS, None)
    summary = calibrate.Calibration(problem, root / "cal", root / "specimens").run(budget=12)
    return root, summary


def test_a_twin_calibration_recovers_the_outputs_and_the_modulus(twin):
    root, summary = twin
    assert summary["converged"], summary["relative_error"]
    for target, predicted in zip(summary["targets"], summary["predicted"]):
        assert abs(predicted["mean"] / target["value"] - 1) <= target["tolerance"]
        assert predicted["sd"] > 0                       # two seeds: a spread, not one number
    assert [t["tolerance"] for t in summary["targets"]] == pytest.approx(
        [t["std"] / t["value"] for t in summary["targets"]])
    # E is close to proportional to the bond modulus: the twin's is found within 10%
    assert summary["parameters"]["bond_modulus_MPa"] == pytest.approx(600.0, rel=0.1)
    assert json.loads((root / "cal" / "calibration.json").read_text())["converged"]
    for name in ("calibrated.toml", "calibration.png", "inputs.json", "measured.csv"):
        assert (root / "cal" / name).is_file()


def test_the_specimens_are_built_once_for_the_whole_calibration(twin):
    root, summary = twin
    # the truth campaign built the two specimens; no evaluation built another
    assert len([p for p in (root / "specimens").iterdir() if not p.name.startswith(".")]) == SEEDS
    assert all(e["specimens_built"] == 0 for e in summary["history"])
    assert summary["runs"] == SEEDS * summary["evaluations"]


def test_the_calibrated_campaign_reproduces_the_best_evaluation(twin):
    root, summary = twin
    calibrated = campaign.load(root / "cal" / "calibrated.toml")
    specs = calibrated.run_specs(engine_version=summary_version(root))
    best = summary["history"][summary["best_evaluation"]]
    # the same runs as the best evaluation's: `rfca campaign calibrated.toml` reuses them
    assert sorted(s.run_hash() for s in specs) == sorted(
        json.loads((root / "cal" / "evaluations" / f"{best['index']:03d}.json").read_text())["runs"])
    table = results.results_table(root / "cal", specs)
    assert (table["status"] == "done").all()


def summary_version(root: Path) -> str:
    spec = next((root / "cal" / "runs").iterdir()) / "spec.json"
    return json.loads(spec.read_text())["engine_version"]


def test_a_killed_calibration_resumes_to_the_same_answer_with_the_same_runs(twin):
    """kill -9 on the whole process group of `rfca calibrate` in the middle of an evaluation,
    then the same command again: the answer and every run equal those of an uninterrupted one."""
    import os
    import signal
    import subprocess
    import sys
    import time
    root, _ = twin
    base = root / "base.toml"   # the twin's campaign, with the certified fewer steps
    base.write_text(fewer_steps_toml(BASE))
    args = [sys.executable, "-m", "rfca.cli", "calibrate", "--measured", str(root / "measured.csv"),
            "--campaign", str(base), "--param", "bond_modulus_MPa=200:1500",
            "--seeds", "1", "--tolerance", "0.01", "--budget", "4", "--workers", "1",
            "--specimen-cache", str(root / "specimens")]
    # one parameter cannot bring two targets within 1%: both run the whole budget
    assert subprocess.run([*args, "--out", str(root / "whole")], capture_output=True).returncode == 1
    cut = root / "cut"
    proc = subprocess.Popen([*args, "--out", str(cut)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    second = cut / "evaluations" / "001.json"
    deadline = time.time() + 600
    while time.time() < deadline and not (second.exists()
                                          and any((cut / "runs").glob(".*.partial-*"))):
        time.sleep(0.5)
    assert proc.poll() is None, "the calibration ended before it could be killed"
    time.sleep(2.0)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (cut / "calibration.json").exists()
    assert subprocess.run([*args, "--out", str(cut)], capture_output=True).returncode == 1
    whole = json.loads((root / "whole" / "calibration.json").read_text())
    resumed = json.loads((cut / "calibration.json").read_text())
    for key in ("parameters", "predicted", "relative_error", "runs", "identifiability"):
        assert resumed[key] == whole[key], key
    for a, b in zip(whole["history"], resumed["history"]):
        assert {k: a[k] for k in ("values", "mean", "relative_error")} == \
               {k: b[k] for k in ("values", "mean", "relative_error")}
