"""One run end to end, its stages composed: the specimen stage (rfca.stages.specimen), then the
test stage (rfca.stages.test), into a self-describing directory.

The run is built in a staging directory beside its final place and renamed into place when it is
done or has failed, so a finished run is never half-written and a failed one keeps its log.
"""
from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from . import __version__
from .engines import get_engine
from .engines.base import Engine
from .errors import InputError
from .runspec import RunSpec
from .stages.launch import Progress
from .stages.specimen import (check_built_specimen, packer_for, provide_specimen, read_summary,
                              specimen_progress)
from .stages.test import loading_progress, run_test
from .workspace import (SPEC_FILE, check_unclaimed, end_attempt, end_failed_attempt, mark_running,
                        read_status, staging_dir, stopped_attempts, without_nan,
                        write_json_atomic, write_text_atomic)


def stages(run_spec: RunSpec) -> list[tuple[str, str]]:
    """A run's pipeline, the one place that knows it: each stage with the engine that runs it.
    The specimen stage leaves an engine-neutral packing (specimen.PACKING_FILE), so any packer
    feeds the test engine."""
    return [("specimen", run_spec.specimen.packer), ("test", run_spec.engine)]


def reproducibility(packer: Engine, engine: Engine, specimen_summary: dict,
                    test_threads: int = 1) -> dict:
    """Whether a run gives the same bytes however often it is rerun, interrupted or resumed:
    both its specimen's build (by ``packer``) and its test stage (by ``engine``) must (the result
    record's two fields)."""
    reasons = [f"{stage} {reason}" for stage, reason in (
        ("specimen", packer.reproducibility(specimen_summary.get("engine_threads", 1))),
        ("test", engine.reproducibility(test_threads))) if reason is not None]
    return {"reproducible": not reasons, "not_reproducible_because": "; ".join(reasons) or None}


def run_progress(packer: Engine, engine: Engine) -> Callable[[Path], tuple[float, float]]:
    """How far an attempt at a run got: its specimen (specimen_progress), then its test stage
    (loading_progress)."""
    built, loaded = specimen_progress(packer, "specimen"), loading_progress(engine)
    return lambda attempt: (built(attempt), loaded(attempt))


def run(run_spec: RunSpec, out: Path, engine: Engine | None = None,
        specimen_cache: Path | None = None, specimen_dir: Path | None = None,
        progress: Progress | None = None) -> dict:
    """Run one test into ``out`` (idempotent: a done run with the same spec is returned as is).

    With ``specimen_cache`` the compacted specimen is taken from (or built into) that cache; with
    ``specimen_dir`` it is one built beforehand by ``prepare_specimen`` from the same inputs
    (checked before anything runs). Either is copied into the run directory, which stays
    self-describing. Otherwise the run builds its own, resuming the compaction of an earlier
    attempt at ``out`` that stopped; ``progress`` receives its records per layer.
    """
    engine = engine or get_engine(run_spec.engine)
    profile = engine.profile()
    if run_spec.engine_version and run_spec.engine_version != profile.version:
        raise InputError("engine_version", run_spec.engine_version,
                         f"the installed {profile.name} version {profile.version}")
    run_spec = replace(run_spec, engine_version=profile.version)
    out = Path(out)
    status = read_status(out)
    if status is None:
        check_unclaimed(out)
    else:
        if status.get("run_hash") != run_spec.run_hash():
            raise InputError("out", str(out), "an empty directory or one holding this same run "
                             f"(it holds run {status.get('run_hash')})")
        if status.get("status") == "done":
            return json.loads((out / "result.json").read_text())
    if specimen_dir is not None and specimen_cache is not None:
        raise InputError("specimen", str(specimen_dir), "either a specimen built beforehand or a "
                         f"specimen cache ({specimen_cache}), not both")
    packer = packer_for(run_spec.specimen, engine)
    if specimen_dir is not None:
        check_built_specimen(run_spec, engine, Path(specimen_dir))
    attempts = stopped_attempts(out)   # their specimens and test checkpoints are resumed
    staging = staging_dir(out)
    spec_record = dict(run_spec.to_dict(), run_hash=run_spec.run_hash(), rfca_version=__version__)
    write_text_atomic(staging / SPEC_FILE, json.dumps(spec_record, indent=1, sort_keys=True) + "\n")
    mark_running(staging)
    started = time.time()
    try:
        specimen_s = provide_specimen(run_spec, engine, profile, staging / "specimen",
                                      specimen_cache, specimen_dir,
                                      [p / "specimen" for p in attempts], progress)
        result = run_test(run_spec, engine, profile, staging, attempts, progress)
        result.update(reproducibility(packer, engine, read_summary(staging / "specimen"),
                                      run_spec.test_threads))
        result["stages"] = [{"stage": stage, "engine": name} for stage, name in stages(run_spec)]
        result["engine_process_s"] += specimen_s   # both engine processes of this call
        result["wall_time_s"] = time.time() - started
        result["run_hash"] = run_spec.run_hash()
        result["executed_by"] = {"host": socket.gethostname(), "pid": os.getpid()}
        # a diagnostic without a value (the unbalanced force of a specimen whose bonds all
        # failed at once) is null, not a failed run
        write_json_atomic(staging / "result.json", without_nan(result))
    except BaseException as exc:
        raise end_failed_attempt(staging, out, exc, {"run_hash": run_spec.run_hash()},
                                 run_progress(packer, engine))
    end_attempt(staging, out, {"status": "done", "run_hash": run_spec.run_hash()})
    return result
