"""The runs of calibration and diagnosis keep what their analysis reads: records, deck, log,
cracks and the curve (gzipped, the same table); the results tables read them as they read a
campaign's runs. Archived, they leave out the curve and cracks unless a report draws them, and
come back with their results."""
from __future__ import annotations

import gzip
import json

import pandas as pd

from rfca import archive, executor, results, specimen
from rfca.runspec import LoadingSpec, RunSpec
from rfca.workspace import disk_bytes, gzip_in_place

SPEC = RunSpec(specimen=specimen.profile("tiny").specimen(0.3, seed=1),
               loading=LoadingSpec(test="uct"))
RECORDS = ["spec.json", "status.json", "result.json", "summary.json", "echo.json", "engine.log",
           "cracks.csv", "uct.py", "specimen/specimen.json", "specimen/stages.json"]
LEFT_OUT = ["curve_raw.csv", "contacts_peak.csv", "contacts_raw_peak.csv", "particles.csv",
            "snapshot_discs_raw.csv.gz", "specimen/packing.csv", "vtk/discs_00000001.vtu",
            "vtk/discs.pvd"]


def fake_run(tmp_path):
    run = results.run_dir(tmp_path, SPEC.run_hash())
    for name in RECORDS + LEFT_OUT:
        (run / name).parent.mkdir(parents=True, exist_ok=True)
        (run / name).write_text(f"{name}\n")
    (run / "spec.json").write_text(json.dumps(SPEC.to_dict()))
    (run / "status.json").write_text(json.dumps({"status": "done", "run_hash": SPEC.run_hash()}))
    (run / "result.json").write_text(json.dumps({"n_bonds_broken": 3, "peak_MPa": 1.5}))
    pd.DataFrame({"iter": range(0, 5000, 10), "axial_strain": [i * 1e-6 for i in range(500)],
                  "load_Pa": [1e3 * i for i in range(500)]}).to_csv(run / "curve.csv", index=False)
    return run


def test_a_run_keeps_what_the_analysis_reads_and_lists_what_it_left_out(tmp_path):
    run = fake_run(tmp_path)
    curve = (run / "curve.csv").read_bytes()
    before = disk_bytes(run)
    executor.keep_analysis(run, SPEC, drawn=False)
    kept = sorted(str(p.relative_to(run)) for p in run.rglob("*") if p.is_file())
    assert kept == sorted([*RECORDS, "curve.csv.gz", executor.KEPT_FILE])
    assert gzip.decompress((run / "curve.csv.gz").read_bytes()) == curve
    assert json.loads((run / executor.KEPT_FILE).read_text())["left_out"] == sorted(LEFT_OUT)
    assert not (run / "vtk").exists() and disk_bytes(run) < before
    table = results.results_table(tmp_path, [SPEC])
    assert table["status"].tolist() == ["done"]
    assert len(results.curves_table(tmp_path, table)) == 500


def test_a_run_the_report_draws_keeps_its_particles_and_contact_table(tmp_path):
    run = fake_run(tmp_path)
    executor.keep_analysis(run, SPEC, drawn=True)
    assert (run / "particles.csv").is_file() and (run / "contacts_peak.csv").is_file()


def test_an_analysis_run_is_archived_without_its_curve_unless_drawn_and_restores_its_result(
        tmp_path):
    run = fake_run(tmp_path / "diagnosis")
    curve = (run / "curve.csv").read_bytes()
    executor.keep_analysis(run, SPEC, drawn=False)
    for kept_curve in (False, True):
        path = tmp_path / f"archive-{kept_curve}.tar.xz"
        archive.add(path, {SPEC.run_hash(): archive.run_members(run, drawn=False,
                                                                curve=kept_curve)})
        copy = archive.read(path)[SPEC.run_hash()]
        # no curve and no cracks unless kept; no figures drawn for an analysis run
        assert ("curve.csv" in copy) == ("cracks.csv" in copy) == kept_curve
        assert not [n for n in copy if n.endswith(".png")]
        record = json.loads(copy[archive.ARCHIVE_FILE])
        assert ("curve.csv.gz" in record["left_out"]) != kept_curve
        assert "uct.py" in record["kept"] and "engine.log" in record["kept"]
        fresh = tmp_path / f"fresh-{kept_curve}"
        assert archive.sync([SPEC], fresh, path, set())[0] == [SPEC.run_hash()]
        table = results.results_table(fresh, [SPEC])
        assert table["status"].tolist() == ["done"] and table["peak_MPa"].tolist() == [1.5]
        restored = results.run_dir(fresh, SPEC.run_hash())
        assert (restored / "result.json").read_bytes() == (run / "result.json").read_bytes()
        assert (restored / "uct.py").read_bytes() == (run / "uct.py").read_bytes()  # reruns it
        assert len(results.curves_table(fresh, table)) == (500 if kept_curve else 0)
        if kept_curve:
            assert (restored / "curve.csv").read_bytes() == curve


def test_gzip_in_place_gives_the_same_bytes_for_the_same_content(tmp_path):
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "curve.csv").write_text("iter,load\n1,2\n")
        (tmp_path / name / "curve.csv").chmod(0o644)
    first, second = (gzip_in_place(tmp_path / n / "curve.csv") for n in ("a", "b"))
    assert first.read_bytes() == second.read_bytes()
    assert first.stat().st_mode & 0o777 == 0o644
