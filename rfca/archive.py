"""Finished runs kept small enough to commit, and restored from there into a campaign.

A paper-size campaign or a long diagnosis outlasts a session, and a machine is not kept from one
day to the next: with ``--archive DIR`` (``rfca campaign``, ``rfca diagnose``; executor.RunPool)
each run's records are copied into DIR/<run hash>/ as it finishes (records verbatim; decks,
curve, cracks and engine log gzipped; a campaign's run with its figures drawn; the particles and
one contact snapshot, rounded and gzipped, only for the runs a report draws) and, before running,
every archived run the directory lacks is restored, so that a rerun on a fresh machine runs only
what is missing. An archived run leaves out the specimen, the raw engine tables, the VTK series
and the checkpoints (``archive.json`` says so); its numbers (result.json, curve.csv) are the
run's own, to the byte. A run of calibration or diagnosis (executor.RUN_LAYOUTS "analysis")
leaves out its curve too, unless a report draws it: those analyses read only result.json, and a
confined quick test's curve (about 7,000 records) is 0.7 MB gzipped, twenty times its records;
its deck reruns it.
"""
from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import pandas as pd

from . import results
from .engines import get_engine
from .runspec import RunSpec
from .workspace import (SPEC_FILE, STATUS_FILE, publish, read_status, staging_dir,
                        write_json_atomic)

ARCHIVE_FILE = "archive.json"
FIGURES = ("curve.png", "cracks.png")   # report.run_figures
VERBATIM = (SPEC_FILE, STATUS_FILE, "result.json", "summary.json", "echo.json", *FIGURES,
            "specimen/specimen.json", "specimen/stages.json")
GZIPPED = ("curve.csv", "cracks.csv", "engine.log")
DRAWN_FLOAT_FORMAT = "%.7g"   # 0.01 um on a 100 mm specimen: far below any disc


def drawn_files(run_dir: Path) -> list[str]:
    """The tables the report reads from the run it draws for an H, beside its records."""
    from .report import network_snapshot
    return ["particles.csv", network_snapshot(run_dir)]


def drawn_runs(specs: list[RunSpec]) -> set[str]:
    """The run hashes the report draws (one per H, report.representative_runs) if all are done."""
    from .report import representative_runs
    plan = pd.DataFrame([dict(status="done", test=s.loading.test,
                              fine_fraction=s.specimen.fine_fraction,
                              sigma3_MPa=s.loading.sigma3_MPa, seed=s.seed, run_dir=s.run_hash())
                         for s in specs])
    return set(representative_runs(plan).values()) if len(plan) else set()


def save(run: Path, archive: Path, drawn: bool, curve: bool = True) -> Path:
    """Copy the finished run at ``run`` into ``archive``/<hash>/, with the tables the report
    draws if ``drawn``, and its curve (and, for a campaign's run, its figures) if ``curve``;
    returns the copy."""
    status = read_status(run)
    if status is None or status.get("status") != "done":
        raise ValueError(f"{run} is not a finished run")
    spec = RunSpec.from_dict(json.loads((run / SPEC_FILE).read_text()))
    final = archive / status["run_hash"]
    staging = staging_dir(final)
    decks = list(get_engine(spec.engine).test_inputs(spec))
    kept, taken = [], set()   # the archive's names; the run's files they come from
    for name in VERBATIM:
        if (run / name).is_file():
            (staging / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(run / name, staging / name)
            kept.append(name)
            taken.add(name)
    for name in (*GZIPPED, *decks):   # a deck is ~45 kB of Python that gzips threefold
        if name == "curve.csv" and not curve:
            continue
        if (run / name).is_file():
            with open(run / name, "rb") as src, gzip.open(staging / f"{name}.gz", "wb") as dst:
                shutil.copyfileobj(src, dst)
        elif (run / f"{name}.gz").is_file():   # a run that keeps what the analysis reads
            shutil.copy2(run / f"{name}.gz", staging / f"{name}.gz")
        else:
            continue
        kept.append(name)
        taken |= {name, f"{name}.gz"}
    # a campaign's run draws none; a run reduced to what an analysis reads (executor.keep_analysis)
    # is archived as it is, its figures left to be drawn from the curve if they are wanted
    if curve and (run / "curve.csv").is_file() and not all((run / n).is_file() for n in FIGURES):
        from .report import run_figures
        kept += [p.name for p in run_figures(run, staging)]
    rounded = []
    if drawn:
        for name in drawn_files(run):
            table = pd.read_csv(run / name)
            table.to_csv(staging / f"{name}.gz", index=False, float_format=DRAWN_FLOAT_FORMAT,
                         compression={"method": "gzip", "mtime": 0})
            rounded.append(name)
    left_out = sorted(str(p.relative_to(run)) for p in run.rglob("*")
                      if p.is_file() and str(p.relative_to(run)) not in {*taken, *kept, *rounded})
    write_json_atomic(staging / ARCHIVE_FILE, {
        "run_hash": status["run_hash"], "kept": kept + rounded,
        "rounded": {name: DRAWN_FLOAT_FORMAT for name in rounded},
        "left_out": left_out if len(left_out) <= 20 else left_out[:20] + [f"... {len(left_out) - 20} more"]})
    publish(staging, final)   # whole or absent; an archived copy is never replaced
    return final


def restore(copy: Path, run: Path) -> None:
    """Put the archived run ``copy`` back as the finished run directory ``run`` (built aside and
    renamed into place whole)."""
    staging = staging_dir(run)
    for path in copy.rglob("*"):
        if path.is_file():
            target = staging / path.relative_to(copy)
            target.parent.mkdir(parents=True, exist_ok=True)
            if path.suffix == ".gz":
                with gzip.open(path, "rb") as src, open(target.with_suffix(""), "wb") as dst:
                    shutil.copyfileobj(src, dst)
            else:
                shutil.copy2(path, target)
    publish(staging, run)


def sync(specs: list[RunSpec], out: Path, archive: Path, drawn: set[str],
         curves: bool = True) -> list[str]:
    """Restore the archived runs of ``specs`` that ``out`` lacks, and archive the done runs of
    ``out`` that ``archive`` lacks (with the tables a report draws for those in ``drawn``, and
    the curves of all if ``curves``, else of those in ``drawn``); returns the hashes restored."""
    restored = []
    for s in specs:
        h = s.run_hash()
        run, copy = results.run_dir(out, h), archive / h
        done_here = results.run_state(out, h)[0] == "done"
        archived = (read_status(copy) or {}).get("status") == "done"
        if archived and not done_here:
            restore(copy, run)
            restored.append(h)
        elif done_here and not archived:
            save(run, archive, h in drawn, curves or h in drawn)
    return restored
