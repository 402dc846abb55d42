"""A campaign directory on disk: its plan, the state of every run, and the tidy results tables.

What remains to do is read from the run directories themselves (signac's post-conditions):
a rerun of a campaign, or `rfca status`, needs no queue or database.
"""
from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

import pandas as pd

from . import __version__
from .errors import InputError
from .runspec import RunSpec
from .workspace import read_status, staging_alive, write_text_atomic

PLAN_FILE = "plan.json"
RESULT_COLUMNS = ["test", "fine_fraction", "sigma3_MPa", "seed", "E_MPa", "E_R2", "E_gauge_MPa",
                  "E_gauge_R2", "poisson_ratio_gauge", "peak_MPa",
                  "peak_deviator_MPa",
                  "axial_strain_at_peak", "residual_MPa", "brittleness", "porosity", "n_particles",
                  "n_fine", "n_coarse", "coordination_number", "n_bonds_initial", "bonds_broken",
                  "inertial_number_max", "stop_reason", "status", "reason", "run_dir", "run_hash",
                  "engine", "engine_version", "rfca_version", "reproducible",
                  "not_reproducible_because"]


def run_dir(campaign_dir: Path, run_hash: str) -> Path:
    return Path(campaign_dir) / "runs" / run_hash


def plan_entry(spec: RunSpec) -> dict:
    """A run's line in plan.json: its hash and its full spec."""
    return dict(run_hash=spec.run_hash(), spec=spec.to_dict())


def write_plan(campaign_dir: Path, entries: Iterable[dict], source: str) -> None:
    """plan.json from ``entries`` (plan_entry; a diagnosis that rewrites its growing plan after
    every point keeps them, not its specs) and the campaign file beside it."""
    campaign_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(campaign_dir / "campaign.toml", source)
    # a run a line: json's C encoder (an indented dump takes its pure-Python one, seconds for a
    # diagnosis's growing plan), and still a file to read and diff
    runs = ",\n".join(json.dumps(e, sort_keys=True, allow_nan=False) for e in entries)
    write_text_atomic(campaign_dir / PLAN_FILE,
                      f'{{"rfca_version": {json.dumps(__version__)}, "runs": [\n{runs}\n]}}\n')


def read_plan(campaign_dir: Path) -> list[RunSpec]:
    path = Path(campaign_dir) / PLAN_FILE
    if not path.exists():
        raise InputError("campaign directory", str(campaign_dir),
                         f"a directory written by 'rfca campaign' (it has no {PLAN_FILE})")
    return [RunSpec.from_dict(r["spec"]) for r in json.loads(path.read_text())["runs"]]


def run_state(campaign_dir: Path, run_hash: str) -> tuple[str, str]:
    """(state, reason): done, failed, running or pending."""
    final = run_dir(campaign_dir, run_hash)
    status = read_status(final)
    if status is not None and status.get("status") == "done":
        return "done", ""
    for staging in final.parent.glob(f".{run_hash}.partial-*"):
        if staging_alive(staging):
            return "running", ""
    if status is not None:
        return "failed", status.get("reason", "")
    return "pending", ""


def results_table(campaign_dir: Path, specs: list[RunSpec]) -> pd.DataFrame:
    """One row per planned run, in a stable order; unfinished runs keep their status."""
    rows = []
    for spec in specs:
        h = spec.run_hash()
        state, reason = run_state(campaign_dir, h)
        row = {"test": spec.loading.test, "fine_fraction": spec.specimen.fine_fraction,
               "sigma3_MPa": spec.loading.sigma3_MPa, "seed": spec.seed,
               "status": state, "reason": reason, "run_dir": f"runs/{h}", "run_hash": h,
               "engine": spec.engine, "engine_version": spec.engine_version}
        if state == "done":
            result = json.loads((run_dir(campaign_dir, h) / "result.json").read_text())
            row.update({k: result.get(k) for k in RESULT_COLUMNS if k in result})
            row["bonds_broken"] = result["n_bonds_broken"]
            row["status"] = "done"
        rows.append(row)
    table = pd.DataFrame(rows).reindex(columns=RESULT_COLUMNS)
    return table.sort_values(["test", "fine_fraction", "sigma3_MPa", "seed"],
                             kind="stable").reset_index(drop=True)


def curves_table(campaign_dir: Path, table: pd.DataFrame) -> pd.DataFrame:
    """Every done run's curve in one long table keyed by run_hash, H, sigma3, test and seed (a run
    restored without its curve adds no rows)."""
    frames = []
    for row in table[table["status"] == "done"].itertuples():
        run = Path(campaign_dir) / row.run_dir
        # gzipped in the runs of calibration and diagnosis (executor.keep_analysis); absent from
        # theirs restored from an archive that left it out (rfca.archive)
        path = next((run / name for name in ("curve.csv", "curve.csv.gz")
                     if (run / name).is_file()), None)
        if path is None:
            continue
        curve = pd.read_csv(path)
        curve.insert(0, "run_hash", row.run_hash)
        curve.insert(1, "test", row.test)
        curve.insert(2, "fine_fraction", row.fine_fraction)
        curve.insert(3, "sigma3_MPa_target", row.sigma3_MPa)
        curve.insert(4, "seed", row.seed)
        frames.append(curve)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _write_parquet_atomic(path: Path, table: pd.DataFrame) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    table.to_parquet(tmp, index=False)
    os.replace(tmp, path)


def write_tables(campaign_dir: Path, specs: list[RunSpec]) -> pd.DataFrame:
    """results.csv/.parquet and curves.parquet, each replaced whole (a kill mid-write leaves the
    previous one)."""
    table = results_table(campaign_dir, specs)
    write_text_atomic(campaign_dir / "results.csv", table.to_csv(index=False))
    _write_parquet_atomic(campaign_dir / "results.parquet", table)
    curves = curves_table(campaign_dir, table)
    if not curves.empty:
        _write_parquet_atomic(campaign_dir / "curves.parquet", curves)
    return table
