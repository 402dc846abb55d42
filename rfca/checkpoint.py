"""A stopped run carried to another machine: the attempt that got furthest, as one ``.tar.xz``
file of names relative to the run directory (``carry_out``), unpacked into a fresh directory as
a stopped attempt there (``carry_in``), from which ``runner.run`` resumes it as from one left at
the same place: the specimen as built so far, the test from its newest checkpoint.

The engine logs stay behind (each attempt writes its own, and they name the machine's paths);
everything else of the attempt travels, so the resumed run ends with the bytes of one never
interrupted (tests/engine/test_yade_runs.py).
"""
from __future__ import annotations

import json
import os
import tarfile
import tempfile
from pathlib import Path

from . import archive
from .engines import get_engine
from .errors import InputError
from .runspec import RunSpec
from .stages.specimen import packer_for
from .workspace import RUNNING_FILE, SPEC_FILE, check_unclaimed, read_status, stopped_attempts

LEFT_BEHIND = (".log", RUNNING_FILE)   # name endings a carried attempt leaves behind


def stopped_spec(run_dir: Path) -> RunSpec:
    """The spec of the stopped run at ``run_dir``, or an InputError naming ``run_dir``."""
    status = read_status(run_dir)
    if status is None or not (run_dir / SPEC_FILE).is_file():
        raise InputError("run_dir", str(run_dir), "a run directory of 'rfca run' or a campaign's "
                         f"runs/* (it has no {SPEC_FILE} and status)")
    if status.get("status") == "done":
        raise InputError("run_dir", str(run_dir), "a run that stopped before it finished (this "
                         "one is done: its records are what to keep)")
    return RunSpec.from_dict(json.loads((run_dir / SPEC_FILE).read_text()))


def furthest_attempt(run_dir: Path, spec: RunSpec) -> Path:
    """Of the stopped attempts at ``run_dir``, the one that got furthest (runner.run_progress)."""
    from .runner import run_progress
    engine = get_engine(spec.engine)
    progress = run_progress(packer_for(spec.specimen, engine), engine)
    attempts = stopped_attempts(run_dir)
    if not attempts:
        raise InputError("run_dir", str(run_dir), "a run no process is working on now (stop it "
                         "first: its newest checkpoint is what travels)")
    return max(attempts, key=progress)


def carry_out(run_dir: Path, path: Path) -> dict:
    """Write the furthest stopped attempt at ``run_dir`` into ``path`` (a .tar.xz file, written
    aside and renamed into place); returns what it holds."""
    run_dir, path = Path(run_dir), archive.check_path("--out", path)
    spec = stopped_spec(run_dir)
    attempt = furthest_attempt(run_dir, spec)
    names = sorted(str(p.relative_to(attempt)) for p in attempt.rglob("*")
                   if p.is_file() and not p.name.endswith(LEFT_BEHIND))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "wb") as raw, tarfile.open(fileobj=raw, mode="w:xz") as tar:
        for name in names:   # relative names only: nothing of this machine's paths travels
            tar.add(attempt / name, arcname=name, recursive=False)
    os.replace(tmp, path)
    checkpoints = get_engine(spec.engine).checkpoint_files()
    return {"run_hash": spec.run_hash(), "files": len(names), "bytes": path.stat().st_size,
            "test_checkpoint": all((attempt / n).is_file() for n in checkpoints)}


def carry_in(path: Path, out: Path) -> RunSpec:
    """Unpack the carried attempt ``path`` into ``out`` (new or empty) as a stopped attempt
    there; returns its run's spec."""
    out = Path(out)
    check_unclaimed(out)
    with tarfile.open(path, mode="r:xz") as tar:
        if SPEC_FILE not in tar.getnames():
            raise InputError("file", str(path), "a file written by 'rfca checkpoint' (it holds "
                             f"no {SPEC_FILE})")
        spec = RunSpec.from_dict(json.loads(tar.extractfile(SPEC_FILE).read()))
        out.mkdir(parents=True, exist_ok=True)
        tar.extractall(out, filter="data")   # the data filter: no member lands outside ``out``
    return spec
