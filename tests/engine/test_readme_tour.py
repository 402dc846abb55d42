"""README's ten-minute tour, run as written: each command read from README.md, run from a fresh
directory with the repository's campaigns/ and scripts/, and what README says it prints and
writes checked. Tiny specimens and small budgets: a few minutes on 2 cores."""
from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from rfca import vtk
from tests.conftest import requires_yade

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.engine, requires_yade]


def tour_commands() -> list[str]:
    """The indented command lines of README's tour section, in order."""
    text = (ROOT / "README.md").read_text()
    tour = text[text.index("## A ten-minute tour"):]
    tour = tour[:tour.index("\n## ", 5)]
    return [line.strip() for line in tour.splitlines()
            if line.startswith("    ") and line.split()[0] in ("rfca", "xvfb-run")]


def test_the_tour_lists_every_step():
    commands = [c.split()[1] if c.startswith("rfca") else "paraview" for c in tour_commands()]
    assert commands == ["run", "campaign", "status", "report", "calibrate", "diagnose", "design",
                        "paraview"]


@pytest.mark.timeout(1800)
def test_the_readme_tour_runs_as_written(tmp_path):
    for shared in ("campaigns", "scripts"):
        (tmp_path / shared).symlink_to(ROOT / shared)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    printed: dict[str, subprocess.CompletedProcess] = {}
    for command in tour_commands():
        argv = shlex.split(command)
        step = argv[1] if argv[0] == "rfca" else "paraview"
        if step == "paraview" and not (shutil.which("pvbatch") and shutil.which("xvfb-run")):
            continue   # ParaView is optional: its files are checked below
        printed[step] = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True,
                                       text=True, timeout=1200)
        expected = 0
        if step == "calibrate":   # exit code 1 when not converged, as README says
            converged = json.loads((tmp_path / "runs/calibration/calibration.json").read_text())
            expected = 0 if converged["converged"] else 1
        assert printed[step].returncode == expected, (command, printed[step].stderr[-3000:])
    runs = tmp_path / "runs"

    result = json.loads((runs / "first/result.json").read_text())
    assert result["status"] == "done" and result["peak_MPa"] > 0 and result["E_MPa"] > 0
    out = printed["run"].stdout
    assert all(f'"{key}"' in out for key in ("status", "E_MPa", "peak_MPa", "porosity", "steps",
                                             "reproducible"))
    assert "drew runs/first/curve.png, runs/first/cracks.png" in out
    assert all((runs / "first" / name).exists() for name in ("curve.csv", "cracks.csv",
                                                              "engine.log", "uct.py"))
    for dataset in ("discs", "contacts", "cracks"):
        assert len(vtk.read_pvd(runs / "first/vtk" / f"{dataset}.pvd")) >= 4

    assert re.search(r"campaign tour: 4 runs, 4 done, 0 failed, \d+ s; results in "
                     r"runs/tour/results.csv", printed["campaign"].stdout)
    table = pd.read_csv(runs / "tour/results.csv")
    assert len(table) == 4 and (table["status"] == "done").all()
    assert (runs / "tour/fits.json").exists() and len(list((runs / "tour/runs").iterdir())) == 4
    assert printed["status"].stdout.strip().endswith("4 done, 0 failed, 0 running, 0 pending")
    assert printed["report"].stdout.strip() == "wrote runs/tour/report/index.html"
    assert (runs / "tour/report/lab_comparison.csv").exists()

    calibration = printed["calibrate"].stdout
    assert re.search(r"(NOT )?converged.* after 2 evaluations, 4 DEM runs", calibration)
    assert all((runs / "calibration" / n).exists() for n in ("calibration.json", "calibrated.toml",
                                                             "calibration.png"))

    diagnosis = json.loads((runs / "diagnosis/diagnosis.json").read_text())
    assert diagnosis["verdict"] and "fine_stiffness" in printed["diagnose"].stdout
    assert (runs / "diagnosis/diagnosis.png").exists()
    assert (runs / "diagnosis/with_effect.toml").exists() == bool(diagnosis["named_effect"])
    # one specimen per H and seed (3 H x 2 seeds), shared by the campaign, calibration and diagnosis
    assert len([p for p in (runs / "tour/specimens").iterdir() if not p.name.startswith(".")]) == 6

    design = json.loads((runs / "design/design.json").read_text())
    assert set(design["verdicts"]) >= {"E_MPa", "c_MPa", "phi_deg"} and design["recipe"]
    assert "F:Q:G:W" in printed["design"].stdout
    if "paraview" in printed:
        assert (runs / "first/end.png").stat().st_size > 20_000
