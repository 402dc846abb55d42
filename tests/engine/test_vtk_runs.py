"""VTK snapshots of real tiny runs: they read back with meshio and ParaView, hold every disc and
bond, agree with curve.csv at the same step, and do not change a single number."""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rfca import vtk
from rfca.runspec import LoadingSpec, RunSpec
from tests.conftest import requires_yade

pytestmark = [pytest.mark.engine, requires_yade]
TESTS = [("uct", "uct"), ("triaxial_fast_0.2", "triaxial"), ("tension", "tension")]


def _snapshots(run_dir: Path) -> pd.DataFrame:
    return pd.read_csv(run_dir / "vtk" / "snapshots.csv")


@pytest.mark.parametrize("name, test", TESTS)
def test_snapshots_read_back_with_every_disc_and_bond_and_agree_with_the_curve(runs, name, test):
    d = runs[name]
    result = json.loads((d / "result.json").read_text())
    curve = pd.read_csv(d / "curve.csv").set_index("iter")
    index = _snapshots(d)
    n_bonds = result["n_bonds_initial"]
    for dataset in vtk.DATASETS:
        assert [s for s, _ in vtk.read_pvd(d / "vtk" / f"{dataset}.pvd")] == index["step"].tolist()
    loading = index[index["moments"] != "bonded"]
    assert set(loading["step"]) <= set(curve.index)   # snapshots sit on curve records
    for row in index.itertuples():
        discs = vtk.read_snapshot(d / "vtk" / f"discs_{row.step:08d}.vtu")
        contacts = vtk.read_snapshot(d / "vtk" / f"contacts_{row.step:08d}.vtu")
        cracks = vtk.read_snapshot(d / "vtk" / f"cracks_{row.step:08d}.vtu")
        assert len(discs.points) == result["n_particles"]
        bonded = contacts.cell_data["bonded"][0]
        broken = contacts.cell_data["broken"][0]
        assert int(bonded.sum() + broken.sum()) == n_bonds
        expected_broken = 0 if row.moments == "bonded" else curve.loc[row.step, "bonds_broken"]
        assert int(broken.sum()) == len(cracks.cells_dict.get("line", [])) == expected_broken
        assert int(bonded.sum()) == n_bonds - expected_broken
    assert index["n_bonds_broken"].iloc[-1] == result["n_bonds_broken"] > 0


@pytest.mark.parametrize("name, test", TESTS)
def test_snapshots_at_the_contact_table_moments_hold_those_tables(runs, name, test):
    d = runs[name]
    summary = json.loads((d / "summary.json").read_text())
    index = _snapshots(d)
    moments = index["moments"].str.split("+")
    assert set(summary["snapshots"]) <= {m for ms in moments for m in ms}
    for label in summary["snapshots"]:
        step = int(index.loc[moments.apply(lambda ms: label in ms), "step"].iloc[0])
        table = pd.read_csv(d / f"contacts_{label}.csv")
        ids = vtk.read_snapshot(d / "vtk" / f"discs_{step:08d}.vtu").point_data["id"]
        mesh = vtk.read_snapshot(d / "vtk" / f"contacts_{step:08d}.vtu")
        lines = {tuple(sorted(ids[c])): k for k, c in enumerate(mesh.cells_dict["line"])}
        data = mesh.cell_data
        # every interaction of the contact table is a line with its force and bond state
        at = [lines[(min(a, b), max(a, b))] for a, b in zip(table["id1"], table["id2"])]
        np.testing.assert_allclose(data["normal_force_N"][0][at], table["normal_force_N"],
                                   rtol=1e-5, atol=1e-12)   # 6 digits, single precision
        assert data["bonded"][0][at].tolist() == table["bonded"].astype(int).tolist()
        # the other lines are bonds no longer interacting: no force
        extra = np.setdiff1d(np.arange(len(data["bonded"][0])), at)
        assert np.all(data["normal_force_N"][0][extra] == 0)
        assert np.all(data["bonded"][0][extra] + data["broken"][0][extra] == 1)
    # in between: the first curve record at or after every vtk_every loading steps (records
    # are 25 steps apart, vtk_every a multiple of 25)
    steps = index.loc[index["moments"].str.contains("step"), "step"].to_numpy()
    every = LoadingSpec(test=test).vtk_every
    start = int(index.loc[index["moments"] == "bonded", "step"].iloc[0])
    last = int(pd.read_csv(d / "curve.csv")["iter"].iloc[-1])
    assert steps.tolist() == list(range(start + every, last + 1, every))


def test_vtk_every_changes_the_snapshots_not_the_numbers(runs):
    with_steps, without = runs["uct"], runs["uct_no_vtk"]
    assert (with_steps / "curve.csv").read_bytes() == (without / "curve.csv").read_bytes()
    assert (with_steps / "cracks.csv").read_bytes() == (without / "cracks.csv").read_bytes()
    assert not _snapshots(without)["moments"].str.contains("step").any()
    assert _snapshots(with_steps)["moments"].str.contains("step").sum() >= 3
    specs = [RunSpec.from_dict(json.loads((d / "spec.json").read_text()))
             for d in (with_steps, without)]
    assert specs[0].run_hash() != specs[1].run_hash()   # what the directory holds differs


PVPYTHON_CHECK = """
import sys
from paraview.simple import PVDReader
for path in sys.argv[1:]:
    reader = PVDReader(FileName=path)
    steps = reader.TimestepValues
    reader.UpdatePipeline(steps[-1])
    info = reader.GetDataInformation()
    print(path, len(steps), int(steps[-1]), info.GetNumberOfPoints(), info.GetNumberOfCells())
"""


@pytest.mark.skipif(shutil.which("pvpython") is None, reason="ParaView (pvpython) is not installed")
def test_paraview_opens_the_collections(runs, tmp_path):
    d = runs["uct"] / "vtk"
    script = tmp_path / "open.py"
    script.write_text(PVPYTHON_CHECK)
    paths = [str(d / f"{name}.pvd") for name in vtk.DATASETS]
    out = subprocess.run(["pvpython", str(script), *paths], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    index = _snapshots(runs["uct"])
    last = int(index["step"].iloc[-1])
    lines = {Path(line.split()[0]).stem: line.split()[1:] for line in out.stdout.splitlines()
             if line.endswith(tuple("0123456789")) and ".pvd" in line}
    for name in vtk.DATASETS:
        mesh = vtk.read_snapshot(d / f"{name}_{last:08d}.vtu")
        assert lines[name] == [str(len(index)), str(last), str(len(mesh.points)),
                               str(sum(len(c.data) for c in mesh.cells))]


PVPYTHON_READ_ALL = """
import sys
from paraview.simple import OpenDataFile
for path in sys.argv[1:]:
    reader = OpenDataFile(path)
    reader.UpdatePipeline()
    info = reader.GetDataInformation()
    print(path, info.GetNumberOfPoints(), info.GetNumberOfCells())
"""


@pytest.mark.skipif(shutil.which("pvpython") is None, reason="ParaView (pvpython) is not installed")
@pytest.mark.parametrize("name", ["uct", "tension"])
def test_every_file_of_a_run_s_vtk_directory_reads_with_meshio_and_paraview(runs, name, tmp_path):
    import meshio
    files = sorted((runs[name] / "vtk").glob("*.vtu"))
    pvd = sorted((runs[name] / "vtk").glob("*.pvd"))
    assert files and len(pvd) == len(vtk.DATASETS)
    cells = {}
    for path in files:
        mesh = meshio.read(path)
        cells[str(path)] = (len(mesh.points), sum(len(c.data) for c in mesh.cells))
    assert any(path.name.startswith("cracks_") and cells[str(path)][1] == 1 and
               vtk.read_snapshot(path).cells[0].data.size == 0 for path in files)   # a placeholder
    script = tmp_path / "read_all.py"
    script.write_text(PVPYTHON_READ_ALL)
    out = subprocess.run(["pvpython", str(script), *map(str, files + pvd)], capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    opened = {line.split()[0]: tuple(map(int, line.split()[1:])) for line in out.stdout.splitlines()
              if line.startswith(str(runs[name]))}
    assert set(opened) == set(map(str, files + pvd))
    assert {p: opened[p] for p in cells} == cells   # ParaView sees what meshio reads

