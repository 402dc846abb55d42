"""rfca diagnose on real tiny YADE runs (twin experiments): "measured" data made by rfca with a
hidden effect on other seeds than the diagnosis', plus 3% noise, handed to `rfca diagnose` with
the base campaign. A strong hidden effect is named and the held-out gap shrinks; data without
one name none; measured at two H only, binder dilution and fine bond strength come out as not
separable. The diagnoses share their screening runs (copied: runs are content-addressed). A
diagnosis with an archive, taken to a fresh machine, restores its runs and names the same."""
from __future__ import annotations

import gzip
import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from rfca import campaign, diagnose, effects
from rfca.executor import RunPool
from tests.conftest import load_with_fewer_steps, requires_yade

# the shared screen (about 100 tiny runs, with the certified fewer steps) is built inside the
# first test
pytestmark = [pytest.mark.engine, requires_yade, pytest.mark.timeout(3600)]

BASE = Path(__file__).resolve().parents[2] / "campaigns" / "diagnose_tiny.toml"
TRIED = "binder_dilution,fine_bond_strength"
SEEDS = 2


@pytest.fixture(scope="module")
def setting(tmp_path_factory):
    root = tmp_path_factory.mktemp("diagnose")
    # uniaxial and tension at three H on two seeds: the cheapest twin that has an H pattern
    return root, load_with_fewer_steps(BASE, tests=["uct", "tension"], seeds=[1, 2])


def twin(root: Path, base, hidden: dict[str, float], trial: int) -> dict:
    options = base.options
    for name, value in hidden.items():
        options = effects.effect(name).options(value, options)
    seeds = (100 + 2 * trial, 101 + 2 * trial)
    with RunPool() as pool:
        data = diagnose.twin_measurements(replace(base, options=options), seeds,
                                          ("peak_MPa", "E_gauge_MPa"), 0.03, trial,
                                          root / "truth", pool, root / "specimens")
    path = root / f"twin-{trial}.csv"
    data.to_csv(path, index=False)
    out = root / f"diagnosis-{trial}"
    first = root / "diagnosis-0" / "runs"
    if first.is_dir() and not (out / "runs").exists():   # the first diagnosis' runs, reused
        shutil.copytree(first, out / "runs", copy_function=os.link)
    problem = diagnose.problem_from(path, base, TRIED, None, SEEDS)
    return diagnose.Diagnosis(problem, out, root / "specimens").run()


@pytest.fixture(scope="module")
def hidden(setting):
    root, base = setting
    return twin(root, base, {"fine_bond_strength": 0.5}, 0)


def test_a_hidden_fine_bond_strength_is_found_and_the_held_out_gap_shrinks(setting, hidden):
    root, _ = setting
    s = hidden
    assert "fine_bond_strength" in (s["named_effect"], *s["not_separable_from"]), s["verdict"]
    assert s["gap_after"] < 0.7 * s["gap_before"]
    c = next(c for c in s["candidates"] if c["effect"] == "fine_bond_strength")
    assert c["significant"] and c["value"] < 1.0   # weaker bonds on the fines, as hidden
    out = root / "diagnosis-0"
    assert campaign.load(out / "with_effect.toml").options != campaign.load(BASE).options
    for name in ("diagnosis.json", "diagnosis.png", "results.csv", "report/index.html"):
        assert (out / name).is_file()
    assert s["runs"] <= sum(s["planned_runs"].values())


def test_data_without_an_effect_name_none(setting, hidden):
    root, base = setting
    s = twin(root, base, {}, 1)
    assert s["named_effect"] is None, s["verdict"]
    assert s["gap_after"] is None and s["gap_before"] > 0


def test_binder_dilution_and_fine_bond_strength_are_not_separable_on_two_H(setting, hidden):
    # both weaken the bonds more as the fines grow; measured at two H, where either pattern is
    # one difference between them, the data cannot tell them apart
    root, base = setting
    rows = pd.read_csv(root / "twin-0.csv")
    path = root / "twin-two-H.csv"
    rows[rows["fine_fraction"] != 0.3].to_csv(path, index=False)
    out = root / "diagnosis-two-H"
    shutil.copytree(root / "diagnosis-0" / "runs", out / "runs", copy_function=os.link)
    problem = diagnose.problem_from(path, base, TRIED, None, SEEDS)
    s = diagnose.Diagnosis(problem, out, root / "specimens").run()
    assert {s["named_effect"], *s["not_separable_from"]} == {"binder_dilution",
                                                             "fine_bond_strength"}, s["verdict"]
    assert "not separable" in s["verdict"]


def test_a_diagnosis_taken_to_a_fresh_machine_by_its_archive_runs_no_engine_and_names_the_same(
        setting, hidden):
    root, base = setting
    problem = diagnose.problem_from(root / "twin-0.csv", base, TRIED, None, SEEDS)
    archive = root / "runs.tar.xz"
    # the finished diagnosis, resumed with an archive: nothing is left to run, every run archived
    diagnose.Diagnosis(problem, root / "diagnosis-0", root / "specimens").run(archive=archive)
    fresh = root / "fresh-machine"
    s = diagnose.Diagnosis(problem, fresh / "diagnosis", fresh / "specimens").run(archive=archive)
    # no specimen was built, so no engine started: every run came back from the archive
    assert not any((fresh / "specimens").glob("*/specimen.json"))
    restored = list((fresh / "diagnosis" / "runs").glob("*/archive.json"))
    assert len(restored) == s["runs"] == hidden["runs"]
    # the same diagnosis, every number of it: the effect named, each candidate's fit and power,
    # the held-out reruns' gaps (only its wall time differs)
    first, moved = (json.loads((d / diagnose.RESULT_FILE).read_text())
                    for d in (root / "diagnosis-0", fresh / "diagnosis"))
    assert {k: v for k, v in moved.items() if k != "wall_s"} == \
        {k: v for k, v in first.items() if k != "wall_s"}
    assert (s["named_effect"], s["gap_after"]) == (hidden["named_effect"], hidden["gap_after"])
    # every run comes back with its result, to the byte; only the runs the report draws (one
    # per H) with their curve, which no analysis reads and which is most of a run's bytes
    drawn = problem.report_runs()
    for copy in restored:
        run, original = copy.parent, root / "diagnosis-0" / "runs" / copy.parent.name
        assert (run / "result.json").read_bytes() == (original / "result.json").read_bytes()
        assert (run / "curve.csv").is_file() == (run.name in drawn)
        if run.name in drawn:
            with gzip.open(original / "curve.csv.gz", "rb") as curve:
                assert (run / "curve.csv").read_bytes() == curve.read()
    assert len(drawn) == 3 and (fresh / "diagnosis" / "report" / "index.html").is_file()
