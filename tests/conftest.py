"""Shared by all tests: the paper's reference data, the mark that skips without YADE, and the groups
of tests a run on several pytest workers keeps on one worker."""
from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

import pandas as pd
import pytest
import tomli_w

from rfca.campaign import Campaign, parse

# The paper's tables the tests check against: copies of ../shared/reference (the transcription
# beside the project checkout), so that they run on any clone; test_reference_copies checks them.
REFERENCE = Path(__file__).resolve().parent / "data" / "reference"
SHARED_REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference"


def reference_csv(name: str) -> pd.DataFrame:
    """One of the paper's tables (tests/data/reference)."""
    return pd.read_csv(REFERENCE / name, comment="#")


requires_yade = pytest.mark.skipif(shutil.which("yade") is None, reason="yade is not installed")

# The certified fewer-steps loading (docs/validation/paper-tests.md#fewer-steps-certified; the
# engine test test_density_scaling_and_a_fast_start_cut_the_steps_and_stay_quasi_static certifies
# it on `tiny`): the engine tests of whole diagnoses and calibrations load with it, a third of
# the plain steps, since they test the analysis, not the loading rate.
FEWER_STEPS = {"density_scaling": 2.0, "fast_rate_factor": 2.0}


def fewer_steps_toml(path: Path, **campaign_keys) -> str:
    """The campaign file ``path`` as TOML loading with FEWER_STEPS, its [campaign] keys set to
    ``campaign_keys``."""
    data = tomllib.loads(path.read_text())
    data.setdefault("loading", {}).update(FEWER_STEPS)
    data["campaign"].update(campaign_keys)
    return tomli_w.dumps(data)


def load_with_fewer_steps(path: Path, **campaign_keys) -> Campaign:
    """The campaign ``path`` with FEWER_STEPS (fewer_steps_toml), its source that TOML: what a
    calibration or diagnosis writes from it (calibrated.toml, with_effect.toml) loads alike."""
    text = fewer_steps_toml(path, **campaign_keys)
    return parse(tomllib.loads(text), where=str(path), source=text, base=path.parent)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Groups for pytest-xdist's ``--dist loadgroup`` (scripts/test.sh): an engine test file's
    tests run on one worker, so its module-scoped runs are made once, and the files that share
    the session's tiny runs (tests/engine/conftest.py's ``runs``) run on one worker together.
    Unit tests have no shared runs and spread over the workers one by one."""
    if not config.pluginmanager.hasplugin("xdist"):   # run without it (-p no:xdist): no groups
        return
    by_file: dict[Path, list[pytest.Item]] = {}
    for item in items:
        by_file.setdefault(item.path, []).append(item)
    for path, tests in by_file.items():
        if "engine" not in path.parts:
            continue
        shares = any("runs" in getattr(t, "fixturenames", ()) for t in tests)
        group = "engine-session-runs" if shares else f"engine-{path.stem}"
        for t in tests:
            t.add_marker(pytest.mark.xdist_group(group))
