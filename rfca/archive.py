"""Finished runs kept small in one compressed file, and restored from there into a campaign.

A paper-size campaign or a long diagnosis outlasts a session, and a machine is not kept from one
day to the next: with ``--archive FILE.tar.xz`` (``rfca campaign``, ``rfca calibrate``,
``rfca diagnose``; executor.RunPool) each run's records are added to one xz-compressed tar as it
finishes and, before running, every archived run the directory lacks is restored from it, so that
a rerun on a fresh machine runs only what is missing.

One file holds the whole set (members ``<run hash>/<name>``), so that a set of a thousand runs is
one file to commit, and its runs share their compression: a thousand decks that differ in a few
numbers cost little more than one. Each addition appends an xz stream of its own (the file is
rewritten beside itself and renamed into place, so a kill leaves the old file or the new one,
never half of one); ``compact`` rewrites the set as one stream, as the pool does when it closes.
The file is made byte for byte alike from the same runs (members sorted, no times or owners).

A member is stored as the restored run has it: records verbatim; the curve, cracks, engine log
and decks as text; a campaign's run with its figures drawn; the particles and one contact
snapshot, rounded, only for the runs a report draws. An archived run leaves out the specimen, the
raw engine tables, the VTK series and the checkpoints (``archive.json`` says so); its numbers
(result.json, curve.csv) are the run's own, to the byte. A run of calibration or diagnosis
(executor.RUN_LAYOUTS "analysis") leaves out its curve and its cracks too, unless a report draws
it: those analyses read only result.json, and a confined quick test's curve (about 7,000 records)
and its cracks are many times its records; its deck reruns it.
"""
from __future__ import annotations

import gzip
import io
import json
import os
import shutil
import tarfile
import tempfile
from pathlib import Path

import pandas as pd

from . import results
from .engines import get_engine
from .errors import InputError
from .runspec import RunSpec
from .workspace import SPEC_FILE, STATUS_FILE, publish, read_status, staging_dir

SUFFIX = ".tar.xz"
ARCHIVE_FILE = "archive.json"
FIGURES = ("curve.png", "cracks.png")   # report.run_figures
VERBATIM = (SPEC_FILE, STATUS_FILE, "result.json", "summary.json", "echo.json", *FIGURES,
            "specimen/specimen.json", "specimen/stages.json")
TABLES = ("curve.csv", "cracks.csv", "engine.log")
ANALYSIS_DRAWN_ONLY = ("curve.csv", "cracks.csv")   # what no analysis reads, kept if drawn
DRAWN_FLOAT_FORMAT = "%.7g"   # 0.01 um on a 100 mm specimen: far below any disc


def check_path(flag: str, path: str | Path) -> Path:
    """``path`` as an archive file: it ends with .tar.xz and is not a directory (InputError
    naming ``flag`` otherwise); it need not exist yet."""
    p = Path(path)
    if not p.name.endswith(SUFFIX) or p.is_dir():
        raise InputError(flag, str(path), f"a file whose name ends with {SUFFIX} (made if "
                         "missing), not a directory")
    return p.resolve()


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


def _text(path: Path) -> bytes | None:
    """A run's table as text: as written, or gzipped by executor.keep_analysis."""
    if path.is_file():
        return path.read_bytes()
    gz = path.with_name(path.name + ".gz")
    return gzip.decompress(gz.read_bytes()) if gz.is_file() else None


def run_members(run: Path, drawn: bool, curve: bool = True) -> dict[str, bytes]:
    """The archived copy of the finished run at ``run`` (names under its hash, their bytes): the
    tables a report draws if ``drawn``; its curve and cracks (and, for a campaign's run, its
    figures) if ``curve``."""
    status = read_status(run)
    if status is None or status.get("status") != "done":
        raise ValueError(f"{run} is not a finished run")
    spec = RunSpec.from_dict(json.loads((run / SPEC_FILE).read_text()))
    members: dict[str, bytes] = {}
    for name in VERBATIM:
        if (run / name).is_file():
            members[name] = (run / name).read_bytes()
    for name in (*TABLES, *get_engine(spec.engine).test_inputs(spec)):
        if name in ANALYSIS_DRAWN_ONLY and not curve:
            continue
        text = _text(run / name)
        if text is not None:
            members[name] = text
    # a campaign's run draws none; a run reduced to what an analysis reads (executor.keep_analysis)
    # is archived as it is, its figures left to be drawn from the curve if they are wanted
    if curve and (run / "curve.csv").is_file() and not all(n in members for n in FIGURES):
        from .report import run_figures
        with tempfile.TemporaryDirectory() as figures:
            members |= {p.name: p.read_bytes() for p in run_figures(run, Path(figures))}
    rounded = []
    if drawn:
        for name in drawn_files(run):
            members[name] = pd.read_csv(run / name).to_csv(
                index=False, float_format=DRAWN_FLOAT_FORMAT).encode()
            rounded.append(name)
    taken = {*members, *(f"{n}.gz" for n in members)}
    left_out = sorted(str(p.relative_to(run)) for p in run.rglob("*")
                      if p.is_file() and str(p.relative_to(run)) not in taken)
    members[ARCHIVE_FILE] = (json.dumps({
        "run_hash": status["run_hash"], "kept": sorted(n for n in members if n not in rounded)
        + rounded, "rounded": {name: DRAWN_FLOAT_FORMAT for name in rounded},
        "left_out": left_out if len(left_out) <= 20 else
        left_out[:20] + [f"... {len(left_out) - 20} more"]}, indent=2) + "\n").encode()
    return members


def _tar_stream(runs: dict[str, dict[str, bytes]]) -> bytes:
    """One xz stream: a tar of ``runs`` (hash -> members), sorted, without times or owners."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:xz", format=tarfile.PAX_FORMAT) as tar:
        for run_hash in sorted(runs):
            for name in sorted(runs[run_hash]):
                data = runs[run_hash][name]
                info = tarfile.TarInfo(f"{run_hash}/{name}")
                info.size, info.mode, info.mtime = len(data), 0o644, 0
                tar.addfile(info, io.BytesIO(data))
    return buffer.getvalue()


def _replace(path: Path, data_parts: list[bytes], keep_old: bool) -> None:
    """Write ``path`` anew (its old bytes first if ``keep_old``) beside itself, then rename it
    into place: a kill leaves the old file or the new one whole."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    with open(tmp, "wb") as out:
        if keep_old and path.is_file():
            with open(path, "rb") as old:
                shutil.copyfileobj(old, out)
        for part in data_parts:
            out.write(part)
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, path)


def _open(path: Path) -> tarfile.TarFile:
    # ignore_zeros: read on past each appended stream's end-of-archive blocks
    return tarfile.open(path, "r:xz", ignore_zeros=True)


def archived(path: Path) -> set[str]:
    """The hashes of the runs in the archive file ``path`` (none if it does not exist)."""
    if not Path(path).is_file():
        return set()
    with _open(path) as tar:
        return {m.name.split("/", 1)[0] for m in tar if m.isfile()}


def read(path: Path, hashes: set[str] | None = None) -> dict[str, dict[str, bytes]]:
    """The members of the runs ``hashes`` (all if None) in the archive ``path``, in one pass:
    hash -> name -> bytes (a run added twice keeps its first copy)."""
    found: dict[str, dict[str, bytes]] = {}
    added: set[str] = set()
    with _open(path) as tar:
        for member in tar:
            if not member.isfile():
                continue
            run_hash, name = member.name.split("/", 1)
            if hashes is not None and run_hash not in hashes:
                continue
            if run_hash in added and name in found[run_hash]:
                continue   # a second copy of a run, from a concurrent addition: the first wins
            found.setdefault(run_hash, {})[name] = tar.extractfile(member).read()
            added.add(run_hash)
    return found


def add(path: Path, runs: dict[str, dict[str, bytes]]) -> None:
    """Append the runs ``runs`` (hash -> members, run_members) to the archive ``path``."""
    if runs:
        _replace(path, [_tar_stream(runs)], keep_old=True)


def compact(path: Path) -> None:
    """Rewrite the archive ``path`` as one xz stream, its runs sorted: the size a set has when
    its runs share their compression, and the same bytes for the same runs."""
    if Path(path).is_file():
        _replace(path, [_tar_stream(read(path))], keep_old=False)


def restore_members(members: dict[str, bytes], run: Path) -> None:
    """Put one archived run's ``members`` back as the finished run directory ``run`` (built
    aside and renamed into place whole)."""
    staging = staging_dir(run)
    for name, data in members.items():
        target = staging / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    publish(staging, run)


def sync(specs: list[RunSpec], out: Path, path: Path, drawn: set[str],
         curves: bool = True) -> tuple[list[str], list[str]]:
    """Restore the archived runs of ``specs`` that ``out`` lacks, and archive the done runs of
    ``out`` that the archive ``path`` lacks (with the tables a report draws for those in
    ``drawn``, and the curves of all if ``curves``, else of those in ``drawn``); returns the
    hashes restored and those added."""
    have = archived(path)
    missing, new = set(), {}
    for s in specs:
        h = s.run_hash()
        done_here = results.run_state(out, h)[0] == "done"
        if h in have and not done_here:
            missing.add(h)
        elif done_here and h not in have:
            new[h] = run_members(results.run_dir(out, h), h in drawn, curves or h in drawn)
    restored = []
    if missing:
        for h, members in read(path, missing).items():
            restore_members(members, results.run_dir(out, h))
            restored.append(h)
    add(path, new)
    return sorted(restored), sorted(new)
