"""The power bench's records read back: the table the docs give is the one `--table` prints of
the committed record, and the DEM trials it adds are the effects with 90% power at 20%."""
from __future__ import annotations

import copy
import importlib.util
import json
from pathlib import Path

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
