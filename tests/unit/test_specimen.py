import math

import numpy as np
import pandas as pd
import pytest

from rfca import specimen
from rfca.errors import InputError
from tests.conftest import reference_csv


def test_paper_profile_counts_match_table_2():
    table2 = reference_csv("dem_particle_counts.csv")
    for h, total in zip(table2["H"], table2["total_particles"]):
        n_fine, n_coarse = specimen.particle_counts(specimen.profile("paper").specimen(h))
        assert abs(n_fine + n_coarse - total) / total < 0.005, h


def test_counts_follow_eq_2_3_area_fractions():
    spec = specimen.SpecimenSpec(fine_fraction=0.4, width_mm=10, height_mm=20, porosity=0.2,
                                 fine_diameter_mm=(0.5, 0.7), coarse_diameter_mm=(1.5, 2.0),
                                 n_layers=4)
    n_fine, n_coarse = specimen.particle_counts(spec)
    solid = 10 * 20 * 0.8
    assert n_fine == round(4 * solid * 0.4 / (math.pi * 0.6**2))
    assert n_coarse == round(4 * solid * 0.6 / (math.pi * 1.75**2))


def test_loose_layers_do_not_overlap_and_stay_in_their_boxes():
    spec = specimen.profile("tiny").specimen(0.5, seed=3)
    loose = specimen.loose_layers(spec)
    n_fine, n_coarse = specimen.particle_counts(spec)
    assert (loose["class"] == specimen.FINE).sum() == n_fine
    assert (loose["class"] == specimen.COARSE).sum() == n_coarse
    assert sorted(loose["layer"].unique()) == list(range(spec.n_layers))
    for _, layer in loose.groupby("layer"):
        assert specimen.overlap_stats(layer)["overlap_max_rel"] == 0.0
        assert (layer.x_mm - layer.r_mm >= 0).all() and (layer.x_mm + layer.r_mm <= spec.width_mm).all()
        assert (layer.y_mm - layer.r_mm >= 0).all()
        assert (layer.y_mm + layer.r_mm <= layer.fill_height_mm).all()


def test_loose_layers_are_reproducible_by_seed():
    a = specimen.loose_layers(specimen.profile("tiny").specimen(0.3, seed=7))
    b = specimen.loose_layers(specimen.profile("tiny").specimen(0.3, seed=7))
    c = specimen.loose_layers(specimen.profile("tiny").specimen(0.3, seed=8))
    pd.testing.assert_frame_equal(a, b)
    assert not np.allclose(a["x_mm"].to_numpy()[:10], c["x_mm"].to_numpy()[:10])


def test_band_porosity_cuts_discs_exactly():
    # one disc of radius 1 centred on the boundary between two bands: half its area in each
    packing = pd.DataFrame({"x_mm": [5.0], "y_mm": [5.0], "r_mm": [1.0]})
    bands = specimen.band_porosity(packing, width_mm=10, height_mm=10, n_bands=2)
    assert bands == pytest.approx([1 - math.pi / 2 / 50] * 2)
    assert specimen.porosity(packing, 10, 10) == pytest.approx(1 - math.pi / 100)


def test_overlap_stats_relative_to_smaller_radius():
    packing = pd.DataFrame({"x_mm": [0.0, 1.9], "y_mm": [0.0, 0.0], "r_mm": [1.0, 1.0]})
    assert specimen.overlap_stats(packing)["overlap_max_rel"] == pytest.approx(0.1)


@pytest.mark.parametrize("field, value", [("fine_fraction", 0.0), ("fine_fraction", 1.0),
                                          ("fine_fraction", -0.1), ("porosity", 0.9),
                                          ("n_layers", 2.5), ("n_layers", 0), ("seed", "1")])
def test_bad_specimen_values_name_the_field_and_range(field, value):
    with pytest.raises(InputError) as err:
        specimen.profile("tiny").specimen(0.3, **{field: value}) if field != "fine_fraction" \
            else specimen.profile("tiny").specimen(value)
    assert field in str(err.value) and "allowed" in str(err.value)


def test_unknown_profile_lists_choices():
    with pytest.raises(InputError, match="tiny, quick, study, paper"):
        specimen.profile("huge")


def test_compaction_eta_weights_later_layers_by_the_discs_they_hold():
    # 8 equal layers: layer k costs k units, 36 in all; after 3 layers (6 units) in 60 s, 30 are left
    assert specimen.compaction_eta_s(60.0, 3, 8) == pytest.approx(300.0)
    assert specimen.compaction_eta_s(60.0, 8, 8) == 0.0
    # resumed after layer 6: layer 7 (7 units) took 70 s, layer 8 (8 units) is left
    assert specimen.compaction_eta_s(70.0, 7, 8, first=6) == pytest.approx(80.0)


def test_a_packing_with_discs_lost_or_added_twice_is_refused():
    from rfca.errors import ParseError
    spec = specimen.profile("tiny").specimen(0.3)
    loose = specimen.loose_layers(spec)
    packing = loose[["x_mm", "y_mm", "r_mm", "class"]]
    specimen.check_counts(specimen.summarize(packing, spec, 24.0))   # as placed: accepted
    twice = pd.concat([packing, packing[packing["class"] == specimen.COARSE].head(2)])
    with pytest.raises(ParseError, match="holds .* coarse discs but .* were placed"):
        specimen.check_counts(specimen.summarize(twice, spec, 24.0))


@pytest.mark.parametrize("name", ["dem_mohr_coulomb.csv", "dem_particle_counts.csv"])
def test_reference_copies_equal_the_shared_transcription(name):
    from tests.conftest import REFERENCE, SHARED_REFERENCE
    if not (SHARED_REFERENCE / name).exists():
        pytest.skip(f"{SHARED_REFERENCE} is not beside this checkout")
    assert (REFERENCE / name).read_bytes() == (SHARED_REFERENCE / name).read_bytes()
