"""Shared fixtures: paths to the paper's reference data, and real tiny runs shared by engine tests."""
from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference"


def reference_csv(name: str) -> pd.DataFrame:
    """A table of ../shared/reference (skips where that folder is not beside the checkout)."""
    path = REFERENCE / name
    if not path.exists():
        pytest.skip(f"{path} is not available")
    return pd.read_csv(path, comment="#")


requires_yade = pytest.mark.skipif(shutil.which("yade") is None, reason="yade is not installed")
