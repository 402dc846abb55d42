"""VTK snapshots (rfca/vtk.py): the conversion of the engine's snapshot tables, on a hand-built
case with known answers and on data recorded from a real tiny YADE run."""
from __future__ import annotations

import json
from pathlib import Path

import meshio
import numpy as np
import pandas as pd
import pytest

from rfca import campaign, outputs, vtk
from rfca.engines.base import EngineOutputs
from rfca.engines.yade import SNAPSHOT_FILES
from rfca.errors import InputError, ParseError
from rfca.runspec import LoadingSpec, RunSpec
from rfca.specimen import COARSE, FINE

# Recorded with `rfca run --test uct -H 0.3 --profile tiny --vtk-every 20000` (commit 8ce3b0c):
# the deck's raw snapshot tables, particles, breaks and summary, and curve.csv at the snapshots.
RECORDED = Path(__file__).resolve().parents[1] / "data" / "vtk_raw"


def recorded() -> EngineOutputs:
    return EngineOutputs(
        particles=pd.read_csv(RECORDED / "particles.csv"), curve=pd.DataFrame(),
        breaks=pd.read_csv(RECORDED / "breaks_raw.csv"), contacts={},
        summary=json.loads((RECORDED / "summary.json").read_text()),
        snapshots={part: pd.read_csv(RECORDED / name) for part, name in SNAPSHOT_FILES.items()})


@pytest.fixture(scope="module")
def converted(tmp_path_factory) -> tuple[Path, pd.DataFrame, EngineOutputs, pd.DataFrame]:
    raw = recorded()
    cracks = outputs.cracks_table(raw.breaks, raw.particles)
    out = tmp_path_factory.mktemp("vtk")
    return out, vtk.write_snapshots(out, raw, cracks), raw, cracks


def test_every_snapshot_reads_back_with_every_disc_and_bond(converted):
    out, index, raw, _ = converted
    n_discs, n_bonds = len(raw.particles), int(raw.summary["n_bonds_initial"])
    for name in vtk.DATASETS:
        series = vtk.read_pvd(out / f"{name}.pvd")
        assert [step for step, _ in series] == index["step"].tolist()
    for step, path in vtk.read_pvd(out / "contacts.pvd"):
        discs = vtk.read_snapshot(out / f"discs_{step:08d}.vtu")
        contacts = vtk.read_snapshot(path)
        assert len(discs.points) == len(contacts.points) == n_discs
        assert len(discs.cells_dict["vertex"]) == n_discs
        bonded = contacts.cell_data["bonded"][0]
        broken = contacts.cell_data["broken"][0]
        # every bond of the bonded specimen is a line, intact or broken, never both
        assert int(bonded.sum() + broken.sum()) == n_bonds
        assert not np.any(bonded & broken)


def test_broken_bonds_agree_with_the_curve_at_the_same_step(converted):
    out, index, raw, _ = converted
    curve = pd.read_csv(RECORDED / "curve_at_snapshots.csv").set_index("iter")
    n_bonds = int(raw.summary["n_bonds_initial"])
    assert index.loc[index["moments"] == "bonded", "n_bonds_broken"].tolist() == [0]
    loading = index[index["moments"] != "bonded"]
    assert set(loading["step"]) == set(curve.index)
    for row in loading.itertuples():
        at = curve.loc[row.step]
        contacts = vtk.read_snapshot(out / f"contacts_{row.step:08d}.vtu").cell_data
        cracks = vtk.read_snapshot(out / f"cracks_{row.step:08d}.vtu").cell_data
        # the deck's own bonded flags against the curve's count from the breaks list
        assert int(contacts["bonded"][0].sum()) == n_bonds - at["bonds_broken"]
        assert len(cracks["break_step"][0]) == at["bonds_broken"]
        for mode, code in vtk.BREAK_MODE_CODE.items():
            assert int((cracks["break_mode"][0] == code).sum()) == at[f"bonds_broken_{mode}"]
            assert int((contacts["break_mode"][0] == code).sum()) == at[f"bonds_broken_{mode}"]
        for kind, code in vtk.CONTACT_TYPE_CODE.items():
            assert int((cracks["contact_type"][0] == code).sum()) == at[f"bonds_broken_{kind}"]
        assert np.all(cracks["break_step"][0] <= row.step)
        assert np.all(cracks["break_axial_strain"][0] <= row.axial_strain + 1e-9)


def test_the_moments_are_those_of_the_contact_tables(converted):
    out, index, raw, _ = converted
    moments = {m for ms in index["moments"] for m in ms.split("+")}
    assert moments == set(raw.summary["snapshots"]) | {"step"}
    for label, strain in raw.summary["snapshot_strain"].items():
        row = index[index["moments"].str.split("+").apply(lambda ms: label in ms)]
        assert row["axial_strain"].tolist() == pytest.approx([strain])
    steps = index.loc[index["moments"] == "step", "step"].to_numpy()
    assert np.all(np.diff(steps) == 20000)   # the recorded run's --vtk-every


def test_discs_carry_radius_class_velocity_and_displacement_since_loading(converted):
    out, index, raw, _ = converted
    particles = raw.particles.sort_values("id")
    bonded = vtk.read_snapshot(out / f"discs_{index['step'].iloc[0]:08d}.vtu")
    end = vtk.read_snapshot(out / f"discs_{index['step'].iloc[-1]:08d}.vtu")
    assert end.point_data["id"].tolist() == particles["id"].tolist()
    assert end.point_data["class"].tolist() == particles["class"].tolist()
    np.testing.assert_allclose(end.point_data["radius_mm"], particles["r_m"] * 1e3, rtol=1e-6)
    assert np.abs(bonded.point_data["displacement_mm"]).max() < 1e-6
    start = particles[["x_m", "y_m"]].to_numpy() * 1e3
    np.testing.assert_allclose(end.point_data["displacement_mm"][:, :2], end.points[:, :2] - start,
                               atol=1e-5)
    # uniaxial compression: the top platen moves down, the discs near it follow
    top = end.points[:, 1] > np.percentile(end.points[:, 1], 90)
    assert np.median(end.point_data["displacement_mm"][top, 1]) < 0
    discs = raw.snapshots["discs"]
    last = discs[discs["iter"] == index["step"].iloc[-1]].sort_values("id")
    np.testing.assert_allclose(end.point_data["velocity_mm_s"][:, 0], last["vx_m_s"] * 1e3,
                               rtol=1e-5, atol=1e-6)


def test_an_empty_crack_dataset_reads_back_as_an_empty_mesh(converted):
    out, index, _, _ = converted
    mesh = vtk.read_snapshot(out / f"cracks_{index['step'].iloc[0]:08d}.vtu")
    assert len(mesh.points) == 0
    assert set(mesh.cell_data) == {"break_axial_strain", "break_step", "break_mode",
                                   "contact_type"}


def test_every_file_reads_with_meshio_itself_the_crack_placeholder_too(converted):
    out, index, _, _ = converted
    for path in sorted(out.glob("*.vtu")):
        assert len(meshio.read(path).cells[0].data) > 0, path
    first = meshio.read(out / f"cracks_{index['step'].iloc[0]:08d}.vtu")
    # before the first break: one zero-length segment marked as no crack
    assert np.ptp(first.points, axis=0).max() == 0
    assert first.cell_data["break_mode"][0].tolist() == [0]
    assert first.cell_data["break_step"][0].tolist() == [-1]


def _hand_built() -> EngineOutputs:
    """Discs 10 (fine, r 1 mm at x 0), 11 (coarse, r 2 mm at x 3 mm), 12 (coarse, r 2 mm at
    (3, 4) mm). Bonded: 10-11 and 11-12. By step 500, 10-11 broke in tension (gone) and 11-12 in
    shear (still in contact), and 10-12 touch unbonded."""
    particles = pd.DataFrame({"id": [10, 11, 12], "class": [FINE, COARSE, COARSE],
                              "x_m": [0.0, 3e-3, 3e-3], "y_m": [0.0, 0.0, 4e-3],
                              "r_m": [1e-3, 2e-3, 2e-3]})
    discs = pd.concat([particles.assign(iter=it)[["iter", "id", "x_m", "y_m"]] for it in (1, 500)])
    discs = discs.assign(vx_m_s=0.0, vy_m_s=0.0, wz_rad_s=0.0)
    discs.loc[(discs["iter"] == 500) & (discs["id"] == 12), ["y_m", "vy_m_s"]] = [3.9e-3, -0.1]
    contacts = pd.DataFrame({"iter": [1, 1, 500, 500], "id1": [10, 12, 12, 10],
                             "id2": [11, 11, 11, 12], "fn_N": [1.0, 2.0, 3.0, 4.0],
                             "fs_N": [0.1, 0.2, 0.3, 0.4], "bonded": [1, 1, 0, 0]})
    index = pd.DataFrame({"label": ["bonded", "end", "peak"], "iter": [1, 500, 500],
                          "time_s": [0.0, 1.0, 1.0], "axial_strain": [0.0, 0.004, 0.004]})
    breaks = pd.DataFrame({"id1": [10, 11], "id2": [11, 12], "mode": ["tensile", "shear"],
                           "iter": [400, 450], "time_s": [0.8, 0.9],
                           "axial_strain": [0.002, 0.003], "x_m": [1e-3, 3e-3], "y_m": [0, 2e-3]})
    return EngineOutputs(particles=particles, curve=pd.DataFrame(), breaks=breaks, contacts={},
                         summary={"n_bonds_initial": 2},
                         snapshots={"index": index, "discs": discs, "contacts": contacts})


def test_hand_built_snapshot_fields(tmp_path):
    raw = _hand_built()
    cracks = outputs.cracks_table(raw.breaks, raw.particles)
    index = vtk.write_snapshots(tmp_path, raw, cracks)
    assert index["moments"].tolist() == ["bonded", "end+peak"]
    assert index[["n_contacts", "n_bonds_intact", "n_bonds_broken"]].values.tolist() == [
        [2, 2, 0], [3, 0, 2]]
    lines = vtk.read_snapshot(tmp_path / "contacts_00000500.vtu")
    ids = np.array([10, 11, 12])
    pairs = [tuple(sorted(ids[c])) for c in lines.cells_dict["line"]]
    fields = {p: {k: v[0][i] for k, v in lines.cell_data.items()} for i, p in enumerate(pairs)}
    assert set(pairs) == {(10, 11), (11, 12), (10, 12)}
    assert fields[(10, 11)]["break_mode"] == vtk.BREAK_MODE_CODE["tensile"]
    assert fields[(10, 11)]["normal_force_N"] == 0 and fields[(10, 11)]["bonded"] == 0
    assert fields[(11, 12)]["break_mode"] == vtk.BREAK_MODE_CODE["shear"]
    assert fields[(11, 12)]["normal_force_N"] == pytest.approx(3.0)
    assert fields[(10, 12)]["broken"] == 0 and fields[(10, 12)]["bonded"] == 0
    assert fields[(10, 12)]["contact_type"] == vtk.CONTACT_TYPE_CODE["II"]
    assert fields[(11, 12)]["contact_type"] == vtk.CONTACT_TYPE_CODE["I"]

    crack = vtk.read_snapshot(tmp_path / "cracks_00000500.vtu")
    a, b = crack.points[crack.cells_dict["line"][0]]
    # across the line of centres of 10 (r 1) and 11 (r 2) at their contact point, 2 min(R) long
    np.testing.assert_allclose(a, [1.0, -1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(b, [1.0, 1.0, 0.0], atol=1e-6)
    assert crack.cell_data["break_axial_strain"][0].tolist() == pytest.approx([0.002, 0.003])
    discs = vtk.read_snapshot(tmp_path / "discs_00000500.vtu")
    np.testing.assert_allclose(discs.point_data["displacement_mm"][2], [0, -0.1, 0], atol=1e-6)
    np.testing.assert_allclose(discs.point_data["velocity_mm_s"][2], [0, -100, 0], atol=1e-4)
    assert discs.point_data["bonds_broken"].tolist() == [1, 2, 1]


def test_a_bonded_snapshot_that_disagrees_with_the_engine_is_a_parse_error(tmp_path):
    raw = _hand_built()
    raw.summary["n_bonds_initial"] = 3
    with pytest.raises(ParseError, match="'bonded' snapshot and the breaks hold 2 bonds.*"
                                         "installed 3"):
        vtk.write_snapshots(tmp_path, raw, outputs.cracks_table(raw.breaks, raw.particles))


def test_a_bond_that_parted_before_the_bonded_snapshot_is_still_a_bond(tmp_path):
    """As in a triaxial test, where consolidation comes between bonding and loading."""
    raw = _hand_built()
    c = raw.snapshots["contacts"]
    raw.snapshots["contacts"] = c[~((c["iter"] == 1) & (c["id1"] == 10) & (c["id2"] == 11))]
    index = vtk.write_snapshots(tmp_path, raw, outputs.cracks_table(raw.breaks, raw.particles))
    assert index[["n_contacts", "n_bonds_intact", "n_bonds_broken"]].values.tolist() == [
        [2, 2, 0], [3, 0, 2]]
    lines = vtk.read_snapshot(tmp_path / "contacts_00000001.vtu")
    assert lines.cell_data["bonded"][0].tolist() == [1, 1]   # not detected broken yet
    assert sorted(lines.cell_data["normal_force_N"][0].tolist()) == [0.0, 2.0]


@pytest.mark.parametrize("value", [-1, 2.5, "5000", True])
def test_vtk_every_is_validated(value):
    with pytest.raises(InputError, match="vtk_every.*an integer in \\[0, 1e\\+09\\] steps"):
        LoadingSpec(test="uct", vtk_every=value)


def test_vtk_every_is_a_loading_key_of_campaigns(tmp_path):
    text = ('[campaign]\nname = "v"\nengine = "yade"\nprofile = "tiny"\ntests = ["uct"]\n'
            'fine_fractions = [0.3]\nsigma3_MPa = [0.0]\nseeds = [1]\n[loading]\nvtk_every = %s\n')
    path = tmp_path / "c.toml"
    path.write_text(text % "0")
    specs = campaign.load(path).run_specs()
    assert [s.loading.vtk_every for s in specs] == [0]
    default = RunSpec(specimen=specs[0].specimen, loading=LoadingSpec(test="uct"))
    assert specs[0].run_hash() != default.run_hash()   # another spacing is another run
    path.write_text(text % "-5")
    with pytest.raises(InputError, match="loading.vtk_every"):
        campaign.load(path)
