"""rfca verify on real tiny YADE runs: a design's recommended H run on three fresh specimens (a
UCT and two triaxial tests each), c and phi refitted from them, each target judged by the numbers
it reports; rerun, the verification runs nothing again."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from rfca import campaign, design, verify
from rfca.analysis import study
from tests.conftest import requires_yade

pytestmark = [pytest.mark.engine, requires_yade, pytest.mark.timeout(1800)]

ROOT = Path(__file__).resolve().parents[2]
# the tour's campaign: tiny specimens, the certified fewer steps; low confinement, so that the
# triaxial tests peak early
BASE = campaign.load(ROOT / "campaigns" / "tour.toml")
SIGMA3 = (0.05, 0.1)


def test_a_design_is_verified_on_fresh_specimens_target_by_target(tmp_path):
    made = design.run(design.from_toml(ROOT / "campaigns" / "designs" / "weathered_rock.toml", {}),
                      tmp_path / "design")
    out = tmp_path / "verify"
    result = verify.run(tmp_path / "design", BASE, out, seeds=3, sigma3_MPa=SIGMA3,
                        progress="quiet")
    assert result["H"] == pytest.approx(made["recipe"]["at_dem_H"])
    assert result["seeds"] == [2, 3, 4] and result["runs"] == 9 and result["failed"] == 0
    rows = result["targets"]
    assert {"E_MPa", "c_MPa", "phi_deg"} <= set(rows)   # the worked example's targets
    for name in set(verify.SIMULATED) & set(rows):
        r = rows[name]
        s = r["simulated"]
        assert s["ci95"][0] <= s["mean"] <= s["ci95"][1], name
        if r["verdict"] == "not verified":   # only a refit rfca fit would not trust
            assert name in ("c_MPa", "phi_deg") and s["R2"] < study.MIN_R2, r
            continue
        lo, hi = r["window"]
        assert r["met"] == (lo <= s["mean"] <= hi), name   # the verdict is the numbers'
        assert r["predicted"] == made["predicted_at_recipe_H"][name]
    assert rows["E_MPa"]["verdict"] != "not verified"
    assert rows["c_MPa"]["simulated"]["n"] == 3
    assert rows["unit_weight_kN_m3"]["verdict"] == "not verified"
    assert json.loads((out / verify.RESULT_FILE).read_text()) == result
    assert (out / "verification.png").read_bytes()[:4] == b"\x89PNG"
    assert campaign.load(out / verify.CAMPAIGN_FILE).seeds == (2, 3, 4)
    # rerun: every run is found done, none runs again
    stamps = {p: p.stat().st_mtime for p in (out / "runs").glob("*/result.json")}
    again = verify.run(tmp_path / "design", BASE, out, seeds=3, sigma3_MPa=SIGMA3,
                       progress="quiet")
    assert again["targets"] == result["targets"]
    assert {p: p.stat().st_mtime for p in (out / "runs").glob("*/result.json")} == stamps
