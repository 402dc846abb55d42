"""The power bench's records read back: the table the docs give is the one `--table` prints of
the committed record, and the DEM trials it adds are the effects with 90% power at 20%."""
from __future__ import annotations

import copy
import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RECORD = json.loads((ROOT / "docs/diagnosis-quick-twin/diagnosis_power.json").read_text())
_spec = importlib.util.spec_from_file_location("diagnosis_power", ROOT / "bench/diagnosis_power.py")
power = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(power)


def test_the_quick_twin_power_table_in_the_docs_is_what_the_bench_prints_of_its_record():
    docs = (ROOT / "docs/validation/diagnosis.md").read_text()
    rows = [line for line in power.table(RECORD).splitlines() if line.startswith("| ")][1:]
    assert len(rows) == len(RECORD["power_curve"]["detectability"]) == 7
    for row in rows:   # the docs' rows add the predicted columns this older record lacks
        assert row[:-1] in docs, row
    assert "5 of 100 (0.05)" in power.table(RECORD)


def test_the_trials_added_are_the_effects_with_90_percent_power_at_20_percent_then_none():
    # on the quick twin no effect reaches 0.9 at 20%: only the no-effect trials are added
    assert power.powered_cases(RECORD["power_curve"], 2) == ["none", "none"]
    strong = copy.deepcopy(RECORD["power_curve"])
    strong["detectability"]["binder_dilution"]["power"]["0.2"] = 0.95
    value = strong["curve"]["binder_dilution@0.2"]["value"]
    assert power.powered_cases(strong, 1) == [f"binder_dilution={value:.4g}", "none"]


@pytest.mark.parametrize("twin", ["diagnosis-quick-confined", "diagnosis-quick-confined-per-run"])
def test_the_confined_twin_power_and_causes_tables_in_the_docs_are_what_the_bench_prints(twin):
    docs = (ROOT / "docs/validation/diagnosis.md").read_text()
    record = json.loads((ROOT / "docs" / twin / "diagnosis_power.json").read_text())
    causes = json.loads((ROOT / "docs" / twin / "power_causes.json").read_text())
    for table in (power.table(record), power.causes_table(causes)):
        rows = [line for line in table.splitlines() if line.startswith("| ")]
        assert len(rows) >= 8
        for row in rows:
            assert row in docs, row
    # the predictions: more seeds a side (less noise on every row) never lower the power
    for left_out in {p["refit_without"] for p in causes["power_predicted"]}:
        by_seeds = {p["seeds"]: p["power"] for p in causes["power_predicted"]
                    if p["refit_without"] == left_out}
        for name in causes["power_as_run"]:
            assert by_seeds[8][name] <= by_seeds[16][name] <= by_seeds[32][name], (left_out, name)


def test_a_per_run_twin_is_read_from_its_toml_with_the_key_so_its_written_files_keep_it(tmp_path):
    from rfca import campaign, measured
    base = campaign.load(ROOT / "campaigns/diagnose_quick_confined.toml")
    own = power.with_specimens(base, "per_run")
    assert (own.material, own.options, own.loading_by_test) == (
        base.material, base.options, base.loading_by_test)
    specs = own.run_specs()
    assert len({s.specimen for s in specs}) == len(specs) == len(base.run_specs())
    data = tmp_path / "measured.csv"
    data.write_text("fine_fraction,sigma3_MPa,test,quantity,value\n0.3,0,uct,peak_MPa,1.2\n")
    text = campaign.measured_campaign_toml(own, measured.read(data), (1, 2), {}, "with-effect",
                                           "measured.csv", "")
    (tmp_path / "with_effect.toml").write_text(text)
    assert campaign.load(tmp_path / "with_effect.toml").specimens == "per_run"


def test_a_packing_per_run_decorrelates_the_tests_of_one_seed_and_the_docs_quote_its_record():
    shared = json.loads((ROOT / "docs/diagnosis-quick-confined/power_causes.json").read_text())
    own = json.loads((ROOT / "docs/diagnosis-quick-confined-per-run/specimen_rows.json").read_text())
    # the pairs of two tests that one shared packing made correlate 0.6-0.9
    for pair in ("tension 0 MPa E_gauge_MPa ~ triaxial 0.4 MPa E_gauge_MPa",
                 "triaxial 0.4 MPa E_gauge_MPa ~ uct 0 MPa E_gauge_MPa",
                 "triaxial 0.4 MPa peak_MPa ~ uct 0 MPa peak_MPa"):
        assert shared["row_correlation"][pair] > 0.6 and abs(own["row_correlation"][pair]) < 0.3
    assert own["design_effect"] < shared["design_effect"]
    assert power.rows_line(own) in (ROOT / "docs/validation/diagnosis.md").read_text()


def test_the_power_table_lists_each_effect_not_tried_with_why_and_what_admits_it():
    from rfca import effects
    from rfca.materials import ModelOptions
    record = copy.deepcopy(RECORD)
    refusal = effects.effect("density_by_H").refusal(ModelOptions())
    del record["power_curve"]["detectability"]["density_by_H"]
    record["power_curve"]["not_tried"] = [refusal]
    lines = power.table(record).splitlines()
    (row,) = [line for line in lines if line.startswith("| density_by_H |")]
    assert row.startswith(f"| density_by_H | {effects.refusal_text(refusal)} |")
    assert "contact_release = true" in row and row.count("|") == lines[0].count("|")
