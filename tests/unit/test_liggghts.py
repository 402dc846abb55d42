"""The LIGGGHTS packing decks as rendered (no engine): only validated numbers reach them, the
walls and data files are what LIGGGHTS needs, and its outputs are read back or refused."""
from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from rfca import runner, specimen
from rfca.engines import get_engine
from rfca.engines.liggghts import Liggghts, _quote
from rfca.errors import InputError, ParseError
from rfca.materials import Material, ModelOptions
from rfca.runspec import LoadingSpec, RunSpec

SPEC = specimen.profile("tiny").specimen(0.3, seed=3, packer="liggghts")


@pytest.fixture(scope="module")
def rendered():
    loose = specimen.loose_layers(SPEC)
    engine = Liggghts()
    return loose, engine.specimen_params(SPEC, Material(), ModelOptions(), loose), \
        engine.specimen_inputs(SPEC, Material(), ModelOptions(), loose)


def test_every_deck_value_is_a_number_and_the_echo_names_every_parameter(rendered):
    _, params, inputs = rendered
    decks = [name for name in inputs if name.endswith(".in")]
    assert decks == [f"layer_{k}.in" for k in range(SPEC.n_layers)] + ["seat.in"]
    for name in decks:
        header = inputs[name].split("\nunits si\n")[0]   # the parameter block opens each deck
        values = dict(re.findall(r"^variable (\w+) string (\S+)$", header, re.M))
        assert set(values) == set(params), name
        assert all(float(v) == pytest.approx(params[k], rel=1e-15) for k, v in values.items())
    echo = re.search(r"^print '(\{.*\})' file echo.json$", inputs["seat.in"], re.M).group(1)
    assert re.findall(r'"(\w+)": \$\{(\w+)\}', echo) == [(k, k) for k in sorted(params)]


def test_only_plain_words_can_be_quoted_into_a_deck():
    assert _quote("layer 1 of 8") == "layer 1 of 8"
    for hostile in ("x\nshell rm -rf /", "${face}", "a # comment", "run 1 &", "'quoted'"):
        with pytest.raises(ValueError, match="safely"):
            _quote(hostile)


def test_the_top_wall_is_made_of_near_square_triangles_spanning_the_specimen(rendered):
    _, params, inputs = rendered
    vertices = np.array([[float(v) for v in line.split()[1:]]
                         for line in inputs["top.stl"].splitlines() if "vertex" in line])
    triangles = vertices.reshape(-1, 3, 3)
    assert np.all(triangles[:, :, 1] == 0.0)   # a flat wall, placed by each deck
    edges = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2)
    legs = np.sort(edges, axis=1)[:, :2]        # the two legs of each right triangle
    assert np.all(legs[:, 1] / legs[:, 0] <= 2.0)
    assert vertices[:, 0].min() < 0 and vertices[:, 0].max() > params["width_m"]
    assert params["box_xlo"] < vertices[:, 0].min() and vertices[:, 0].max() < params["box_xhi"]


def test_the_layer_data_files_hold_every_loose_disc_once_inside_the_box(rendered):
    loose, params, inputs = rendered
    rows = []
    for k in range(SPEC.n_layers):
        text = inputs[f"loose_{k}.data"]
        body = text.split("Atoms\n\n")[1].strip().splitlines()
        assert f"{len(body)} atoms" in text and "3 atom types" in text
        rows += [[float(v) for v in line.split()] for line in body]
    data = pd.DataFrame(rows, columns=["id", "type", "d", "rho", "x", "y", "z"])
    assert sorted(data["id"].astype(int)) == list(range(1, len(loose) + 1))
    assert np.allclose(data["d"].to_numpy() / 2, loose["r_mm"].to_numpy() * 1e-3)
    assert (data["type"].map({1: specimen.FINE, 2: specimen.COARSE}).to_numpy()
            == loose["class"].to_numpy()).all()
    # one mass per class, in proportion to the class's mean radius
    masses = np.pi * (data["d"] / 2) ** 2 * data["rho"]
    fine, coarse = (masses[data["type"] == t] for t in (1, 2))
    assert np.allclose(fine, params["mass_fine_kg"]) and np.allclose(coarse, params["mass_coarse_kg"])
    assert params["mass_coarse_kg"] / params["mass_fine_kg"] == pytest.approx(
        sum(SPEC.coarse_diameter_mm) / sum(SPEC.fine_diameter_mm))
    assert (data["x"] - data["d"] / 2 >= 0).all() and (data["x"] + data["d"] / 2 <= params["width_m"]).all()
    # the servo must not outrun the neighbour lists (LIGGGHTS: vel_max < skin / (2 dt))
    assert params["max_velocity"] * params["dt_s"] < params["skin_m"] / 2


def test_a_packing_dump_is_read_into_the_neutral_table_and_a_foreign_one_is_refused(tmp_path):
    engine = Liggghts()
    (tmp_path / "packing.dump").write_text(
        "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS ff ff pp\n0 1\n0 1\n0 1\n"
        "ITEM: ATOMS id type radius x y\n1 2 0.001 0.002 0.003\n2 1 0.0002 0.004 0.005\n")
    (tmp_path / "seating.json").write_text(
        '{"width_m": 0.012, "height_m": 0.01, "wall_stress_Pa": 5e4, "seating_stress_Pa": 5e4, '
        '"seating_stop": 2, "seating_steps": 100, "unbalanced_force": 0.001}')
    (tmp_path / "layer_0.json").write_text('{"layer": 0, "stop": 1, "steps": 400}')
    packing, info = engine.read_packing(tmp_path)
    assert packing.to_dict("list") == {"id": [0, 1], "class": [specimen.COARSE, specimen.FINE],
                                       "x_mm": [2.0, 4.0], "y_mm": [3.0, 5.0], "r_mm": [1.0, 0.2]}
    assert info["seating_stop"] == "stress_cap" and info["layers"][0]["stop"] == "target_porosity"
    assert info["steps"] == 500
    specimen.write_packing(tmp_path / specimen.PACKING_FILE, packing)
    pd.testing.assert_frame_equal(specimen.read_packing(tmp_path / specimen.PACKING_FILE), packing)
    (tmp_path / "packing.dump").write_text("ITEM: ATOMS id type x y\n1 1 0 0\n")
    with pytest.raises(ParseError, match="id type radius x y"):
        engine.read_packing(tmp_path)


def test_the_packer_is_part_of_the_specimen_and_checked():
    with pytest.raises(InputError, match="packer"):
        specimen.profile("tiny").specimen(0.3, packer="pfc2d")
    yade_spec = specimen.profile("tiny").specimen(0.3, seed=3)
    assert yade_spec.packer == "yade" and yade_spec != SPEC
    assert runner.stages(RunSpec(specimen=SPEC, loading=LoadingSpec(test="uct"))) == [
        ("specimen", "liggghts"), ("test", "yade")]
    # the packer's decks are part of a run's identity
    assert "packer_digest" in RunSpec(specimen=SPEC, loading=LoadingSpec(test="uct")).state_point()
    assert get_engine("liggghts").specimen_decks({"layer_1.in": "", "layer_0.in": "", "seat.in": ""})[0][0] \
        == "layer_0.in"
