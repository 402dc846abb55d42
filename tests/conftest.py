"""Shared fixtures: paths to the paper's reference data, and real tiny runs shared by engine tests."""
from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest

# The paper's tables the tests check against: copies of ../shared/reference (the transcription
# beside the project checkout), so that they run on any clone; test_reference_copies checks them.
REFERENCE = Path(__file__).resolve().parent / "data" / "reference"
SHARED_REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference"


def reference_csv(name: str) -> pd.DataFrame:
    """One of the paper's tables (tests/data/reference)."""
    return pd.read_csv(REFERENCE / name, comment="#")


requires_yade = pytest.mark.skipif(shutil.which("yade") is None, reason="yade is not installed")
