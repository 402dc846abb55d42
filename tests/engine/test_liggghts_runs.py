"""Real LIGGGHTS packings of tiny specimens, and YADE tests on them: the packing stage on the
other engine, its checks, its resume, and the pipeline's hand-over."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rfca import outputs, runner, specimen
from rfca.runspec import LoadingSpec, RunSpec
from rfca.stages.specimen import prepare_specimen
from rfca.workspace import read_status
from tests.conftest import requires_yade

pytestmark = [pytest.mark.engine, requires_yade,
              pytest.mark.skipif(shutil.which("liggghts") is None, reason="liggghts is not installed")]

SPEC = specimen.profile("tiny").specimen(0.3, seed=1, packer="liggghts")


@pytest.fixture(scope="module")
def uct(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("liggghts") / "uct"
    runner.run(RunSpec(specimen=SPEC, loading=LoadingSpec(test="uct", vtk_every=0)), out)
    return out


def test_liggghts_packs_the_specimen_to_the_checks_of_a_yade_packing(uct):
    summary = json.loads((uct / "specimen" / "specimen.json").read_text())
    assert summary["engine"] == "liggghts" and summary["reproducible"]
    assert (summary["n_fine"], summary["n_coarse"]) == specimen.particle_counts(SPEC)
    assert len(summary["compaction_layers"]) == SPEC.n_layers
    assert all(layer["stop"] == "target_porosity" for layer in summary["compaction_layers"])
    assert summary["seating_stop"] == "stress_cap"
    # the same tolerances as the YADE packings' (tests/engine/test_yade_runs.py)
    assert abs(summary["porosity"] - SPEC.porosity) < 0.03
    assert summary["overlap_max_rel"] < 0.05
    assert summary["layer_porosity_spread"] < 0.1
    packing = specimen.read_packing(uct / "specimen" / specimen.PACKING_FILE)
    assert packing["x_mm"].sub(packing["r_mm"]).min() > -0.01 * SPEC.width_mm
    assert packing["x_mm"].add(packing["r_mm"]).max() < 1.01 * SPEC.width_mm


def test_yade_tests_the_liggghts_packing_and_the_run_records_its_stages(uct):
    result = json.loads((uct / "result.json").read_text())
    assert result["stages"] == [{"stage": "specimen", "engine": "liggghts"},
                                {"stage": "test", "engine": "yade"}]
    assert result["reproducible"]
    curve = pd.read_csv(uct / "curve.csv")
    strain, stress = outputs.loading_branch(curve, "uct")
    i_peak = int(np.argmax(stress))
    assert 0 < i_peak < len(stress) - 1 and stress[-1] < 0.8 * stress[i_peak]   # peaks, softens
    assert result["E_MPa"] > 0 and result["E_R2"] > 0.95
    assert result["n_particles"] == sum(specimen.particle_counts(SPEC))


class Interrupted(Exception):
    """Stands for a killed session while a specimen compacts."""


def test_an_interrupted_liggghts_build_resumes_after_its_last_layer_to_the_same_bytes(uct, tmp_path):
    out = tmp_path / "specimen"
    seen = []

    def stop_after_second_layer(record):
        seen.append(record)
        if record.get("layer") == 2:
            raise Interrupted

    with pytest.raises(Interrupted):
        prepare_specimen(SPEC, out, progress=stop_after_second_layer)
    assert read_status(out)["reason"].startswith("Interrupted")
    records = []
    summary = prepare_specimen(SPEC, out, progress=records.append)
    assert records[0] == {"stage": "resumed", "layer": 2, "layers": SPEC.n_layers}
    assert [r["layer"] for r in records if r["stage"] == "compaction"] == [3, 4]
    assert summary["resumed_after_layer"] == 2
    whole = uct / "specimen"
    assert (out / specimen.PACKING_FILE).read_bytes() == (whole / specimen.PACKING_FILE).read_bytes()
    assert summary["compaction_steps"] == json.loads((whole / "specimen.json").read_text())[
        "compaction_steps"]


def test_a_packing_on_two_mpi_ranks_is_built_and_marked_not_reproducible(tmp_path):
    summary = prepare_specimen(SPEC, tmp_path / "two", threads=2)
    assert summary["engine_threads"] == 2 and not summary["reproducible"]
    assert "2 MPI ranks" in summary["not_reproducible_because"]
    assert abs(summary["porosity"] - SPEC.porosity) < 0.03
