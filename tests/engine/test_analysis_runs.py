"""The analysis on real tiny runs: a Mohr-Coulomb fit and contact types against H."""
from __future__ import annotations

import json

import pandas as pd
import pytest

from rfca import cli
from rfca.analysis import contacts, study
from tests.conftest import requires_yade

pytestmark = [pytest.mark.engine, requires_yade]


def test_mohr_coulomb_fit_of_real_triaxial_runs(runs, tmp_path):
    names = ["triaxial_fast_0", "triaxial_fast_0.2", "triaxial_fast_0.4"]
    table = pd.DataFrame([json.loads((runs[n] / "result.json").read_text()) for n in names])
    assert sorted(table["sigma3_MPa"]) == [0.0, 0.2, 0.4]
    fits = study.fit_results(table)
    mc = fits["mohr_coulomb"][0]
    assert "error" not in mc, mc
    assert mc["c_MPa"] > 0 and 10 < mc["phi_deg"] < 60
    assert mc["c_MPa_se"] > 0 and mc["phi_deg_se"] > 0


def test_contact_types_follow_the_fine_fraction(runs):
    # read where the paper counts them (0.5 MPa, section 4.4.2): under load, where the bonds,
    # installed stress-free, carry the force shares
    shares = {}
    for name, h in (("uct_H0.1", 0.1), ("uct", 0.3), ("uct_H0.7", 0.7)):
        result = json.loads((runs[name] / "result.json").read_text())
        df = pd.read_csv(runs[name] / "contacts_s0.5MPa.csv")
        shares[h] = contacts.contact_statistics(df, result["n_particles"])
    assert shares[0.1]["share_type_III"] < shares[0.3]["share_type_III"] < shares[0.7]["share_type_III"]
    s01 = shares[0.1]
    assert s01["force_share_type_I"] > max(s01["force_share_type_II"], s01["force_share_type_III"])


def test_contacts_command_writes_statistics(runs, capsys):
    run_dir = runs["uct"]
    assert cli.main(["contacts", str(run_dir)]) == 0
    evolution = pd.read_csv(run_dir / "contact_stats.csv")
    assert list(evolution["label"])[0] == "bonded" and "peak" in set(evolution["label"])
    macro = json.loads((run_dir / "crack_stats.json").read_text())
    assert macro["kind"] in {"axial splitting", "shear", "diffuse"}
    assert "macro-crack" in capsys.readouterr().out
