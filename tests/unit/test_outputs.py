import numpy as np
import pandas as pd
import pytest

from rfca import outputs
from rfca.analysis import contacts
from rfca.errors import ParseError


def test_contact_types_by_class():
    types = contacts.contact_type(np.array([1, 0, 0]), np.array([1, 1, 0]))
    assert list(types) == ["I", "II", "III"]


def _raw_curve(iters):
    n = len(iters)
    return pd.DataFrame({"iter": iters, "time_s": np.arange(n) * 1e-3,
                         "axial_strain": np.linspace(0, 1e-3, n), "lateral_strain": np.zeros(n),
                         "gauge_axial_strain": np.linspace(0, 8e-4, n),
                         "gauge_lateral_strain": np.linspace(0, -2e-4, n),
                         "sigma_axial_Pa": np.linspace(0, 2e6, n), "sigma_lateral_Pa": np.full(n, 2e5),
                         "unbalanced_force": np.full(n, 1e-3), "inertial_number": np.full(n, 1e-5)})


def test_curve_counts_broken_bonds_cumulatively_by_mode_and_type():
    cracks = pd.DataFrame({"iter": [15, 25, 25, 45], "mode": ["tensile", "shear", "tensile", "tensile"],
                           "contact_type": ["I", "II", "III", "III"]})
    curve = outputs.curve_table(_raw_curve([10, 20, 30, 40, 50]), cracks)
    assert list(curve["bonds_broken"]) == [0, 1, 3, 3, 4]
    assert list(curve["bonds_broken_tensile"]) == [0, 1, 2, 2, 3]
    assert list(curve["bonds_broken_shear"]) == [0, 0, 1, 1, 1]
    assert list(curve["bonds_broken_III"]) == [0, 0, 1, 1, 2]
    assert curve["sigma1_MPa"].iloc[-1] == pytest.approx(2.0)
    assert curve["deviator_MPa"].iloc[-1] == pytest.approx(1.8)
    assert list(curve.columns[:5]) == ["axial_strain", "lateral_strain", "volumetric_strain",
                                       "sigma1_MPa", "sigma3_MPa"]


def test_breaks_missing_from_the_breaks_list_are_a_parse_error():
    cracks = pd.DataFrame({"iter": [15, 25], "mode": ["tensile", "shear"], "contact_type": ["I", "II"]})
    raw = _raw_curve([10, 20, 30])
    raw["bonds_broken_scanned"] = [0, 1, 2]
    assert list(outputs.curve_table(raw, cracks)["bonds_broken"]) == [0, 1, 2]
    raw["bonds_broken_scanned"] = [0, 1, 3]
    with pytest.raises(ParseError, match="counted 3 broken bonds by iteration 30 .* holds 2"):
        outputs.curve_table(raw, cracks)


def test_loading_branch_flips_sign_for_tension():
    curve = pd.DataFrame({"axial_strain": [0.0, -1e-4], "deviator_MPa": [0.0, -0.2]})
    strain, load = outputs.loading_branch(curve, "tension")
    assert list(strain) == [0.0, 1e-4] and list(load) == [0.0, 0.2]


def test_an_engine_table_without_a_needed_column_is_a_parse_error(tmp_path):
    import json
    from rfca.engines.yade import OUTPUT_COLUMNS, Yade
    for table in ("particles", "breaks_raw"):
        pd.DataFrame(columns=OUTPUT_COLUMNS[table]).to_csv(tmp_path / f"{table}.csv", index=False)
    _raw_curve([10, 20]).drop(columns="sigma_lateral_Pa").to_csv(tmp_path / "curve_raw.csv",
                                                                 index=False)
    (tmp_path / "summary.json").write_text(json.dumps({"snapshots": []}))
    with pytest.raises(ParseError, match="curve_raw.csv lacks the columns sigma_lateral_Pa"):
        Yade().read_outputs(tmp_path)
