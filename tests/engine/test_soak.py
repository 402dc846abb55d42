"""A tiny campaign's process group killed (kill -9) once in every stage that can be killed and
rerun after each kill ends with the numbers of a campaign never interrupted, column by column;
a diagnosis killed at a random moment and rerun ends with the diagnosis of a clean run. The soaks
of many rounds are bench/soak.py (campaigns) and bench/soak_long.py (diagnoses, calibrations),
their records in docs/bench/."""
from __future__ import annotations

import json
import random
import subprocess
import time
from pathlib import Path

import pytest

from rfca import executor
from rfca.campaign import load
from tests import soak
from tests.conftest import requires_yade

pytestmark = [pytest.mark.engine, requires_yade]

SOAK = Path(__file__).resolve().parents[1] / "data" / "soak.toml"


@pytest.mark.timeout(1800)   # a clean campaign and five launches of it on a shared machine
def test_a_campaign_killed_in_every_stage_resumes_to_the_numbers_of_a_clean_run(tmp_path):
    clean = tmp_path / "clean"
    executor.run_campaign(load(SOAK), clean, progress="quiet")
    seed = random.randrange(10**6)
    killed = tmp_path / "killed"
    landed = soak.soak(SOAK, killed, soak.stage_kills(random.Random(seed)))
    print(f"soak seed {seed}: kills landed in {landed}")
    assert {"layer", "seating", "test", "after"} <= set(landed), (seed, landed)
    assert soak.differences(clean, killed) == [], seed
    assert (killed / "report" / "index.html").is_file()
    # the specimen was resumed from a checkpoint, and says it is exact
    summary = json.loads(next((killed / "specimens").glob("*/specimen.json")).read_text())
    assert summary["resumed_after_layer"] is not None and summary["reproducible"]


@pytest.mark.timeout(3600)   # a clean diagnosis (30 tiny runs) and a killed one
def test_a_diagnosis_killed_at_a_random_moment_resumes_to_the_diagnosis_of_a_clean_run(tmp_path):
    # one base parameter: 30 runs (bench/soak_long.py soaks the 36-run diagnosis, ten times);
    # the specimens built once for both, so the kill lands in the diagnosis' own work
    argv = [*soak.diagnosis_setting(tmp_path, ("bond_tensile_strength_MPa=0.1:1.5",)),
            "--specimen-cache", str(tmp_path / "specimens")]
    started = time.monotonic()
    clean = subprocess.run([*argv, "--out", str(tmp_path / "clean")], capture_output=True,
                           text=True)
    assert clean.returncode == 0, clean.stderr[-3000:]
    took = time.monotonic() - started
    delays = [random.uniform(0.1, 0.6) * took]
    killed = tmp_path / "killed"
    landed, final = soak.killed_and_rerun([*argv, "--out", str(killed)], killed, delays)
    print(f"diagnosis kill: {took:.0f} s clean, killed after {delays}, landed {landed}")
    assert final.returncode == 0, final.stderr[-3000:]
    assert landed, "the launch finished before its kill"
    assert soak.differing_keys(tmp_path / "clean" / "diagnosis.json",
                               killed / "diagnosis.json") == []
    # the runs keep what the diagnosis reads: no VTK series, the curve gzipped
    run = next(p for p in (killed / "runs").iterdir() if (p / "kept.json").is_file())
    assert (run / "curve.csv.gz").is_file() and not (run / "vtk").exists()
    assert "disk: " in final.stdout
