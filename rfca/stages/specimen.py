"""The specimen stage: the loose fill, the packer's compaction decks run in order (a finished deck
skipped, a stopped one resumed from its newest checkpoint), the checked packing and its summary;
built alone (``prepare_specimen``), into a cache shared by many runs (``cached_specimen``) or
into a run's own ``specimen/`` (``provide_specimen``)."""
from __future__ import annotations

import fcntl
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from .. import validate
from ..engines import get_engine
from ..engines.base import Engine, EngineProfile
from ..errors import InputError
from ..materials import Material, ModelOptions
from ..runspec import RunSpec, deck_digest, state_hash
from ..specimen import (PACKING_FILE, SpecimenSpec, check_counts, loose_layers, summarize,
                        write_packing)
from ..workspace import (RUNNING_FILE, SPEC_FILE, STATUS_FILE, check_unclaimed, end_attempt,
                         end_failed_attempt, mark_running, read_status, staging_dir,
                         stopped_attempts, write_json_atomic)
from .launch import (LOG_FILE, Progress, build_progress, check_outputs, execute, resume_checkpoint,
                     same_inputs, write_inputs)

SPECIMEN_SUMMARY = "specimen.json"   # written once a specimen is finished and checked
STAGES_FILE = "stages.json"   # the specimen decks that finished: threads and engine seconds


def read_summary(directory: Path) -> dict:
    """The summary of the finished specimen in ``directory``."""
    return json.loads((directory / SPECIMEN_SUMMARY).read_text())


def specimen_progress(engine: Engine, sub: str = "") -> Callable[[Path], float]:
    """How far the specimen (in ``sub``) of an attempt got: finished (inf), else the time its
    newest checkpoint was saved (-inf without one)."""
    names = engine.checkpoint_files()

    def progress(attempt: Path) -> float:
        d = attempt / sub   # stages.json is rewritten whenever a deck finishes
        return math.inf if (d / SPECIMEN_SUMMARY).is_file() else build_progress(d, names, [STAGES_FILE])
    return progress


def reuse_finished_specimen(workdir: Path, inputs: dict[str, str],
                            previous: Sequence[Path]) -> dict | None:
    """Copy a specimen an earlier attempt finished from exactly these inputs (a run whose test
    stage then failed, say) into ``workdir``; returns its summary."""
    for old in previous:
        if (old / SPECIMEN_SUMMARY).is_file() and same_inputs(old, inputs):
            shutil.copytree(old, workdir, dirs_exist_ok=True,
                            ignore=shutil.ignore_patterns(RUNNING_FILE, STATUS_FILE, SPEC_FILE))
            return read_summary(workdir)
    return None


def build_specimen(spec: SpecimenSpec, material: Material, options: ModelOptions, engine: Engine,
                   profile: EngineProfile, workdir: Path, timeout_s: float,
                   progress: Progress | None = None, previous: Sequence[Path] = (),
                   threads: int = 1) -> dict:
    """Fill, compact and check the specimen in ``workdir`` with the packing ``engine``; returns its
    summary (specimen.json). ``progress`` receives the decks' progress records. An earlier attempt
    in ``previous`` with the same inputs lends its finished specimen, else what it got through:
    its finished decks (skipped here) and its newest checkpoint inside a deck. More than one
    engine thread or MPI rank is faster on large specimens but not bit-reproducible (recorded,
    also when only an earlier attempt that this one resumed ran on them)."""
    loose = loose_layers(spec)
    inputs = engine.specimen_inputs(spec, material, options, loose)
    write_inputs(workdir, inputs)
    finished = reuse_finished_specimen(workdir, inputs, previous)
    if finished is not None:
        return finished
    decks = engine.specimen_decks(inputs)
    stage_files = [STAGES_FILE, *(name for _, outputs in decks for name in outputs)]
    resume_checkpoint(workdir, inputs, engine.checkpoint_files(), previous, stage_files)
    stages = json.loads((workdir / STAGES_FILE).read_text()) if (workdir / STAGES_FILE).is_file() else []
    resumed_after: list[int] = []   # the layer the build says it resumed after, if it did

    def watch(record: dict) -> None:
        if record.get("stage") == "resumed":
            resumed_after.append(record["layer"])
        if progress is not None:
            progress(record)

    done = [deck for deck, outputs in decks if all((workdir / f).is_file() for f in outputs)]
    if done and len(decks) > 1:   # a deck that checkpoints itself says so in its own records
        watch({"stage": "resumed", "layer": len(done), "layers": len(decks) - 1})
    started = time.time()
    for deck, _ in decks:
        if deck in done:
            continue
        log = LOG_FILE if len(decks) == 1 else f"{Path(deck).stem}.log"
        remaining = timeout_s - (time.time() - started)
        seconds = execute(engine.argv(profile, deck, threads), workdir, max(remaining, 1.0),
                          log_name=log, progress=watch)
        stages.append({"deck": deck, "threads": threads, "engine_process_s": seconds})
        write_json_atomic(workdir / STAGES_FILE, stages)
    check_outputs(workdir, engine.expected_specimen_files(),
                  engine.specimen_params(spec, material, options, loose))
    packing, info = engine.read_packing(workdir)
    if not (workdir / PACKING_FILE).is_file():   # the file every test deck reads
        write_packing(workdir / PACKING_FILE, packing)
    summary = summarize(packing, spec, info["height_m"] * 1e3)
    check_counts(summary)
    # the most engine threads any of its attempts ran on
    threads = max([info.get("threads", 1), *(s["threads"] for s in stages)])
    irreproducible = engine.reproducibility(threads)
    summary.update(compaction_steps=info["steps"], compaction_layers=info["layers"],
                   final_wall_stress_MPa=info["wall_stress_Pa"] / 1e6,
                   seating_stop=info["seating_stop"], seating_steps=info["seating_steps"],
                   engine_process_s=sum(s["engine_process_s"] for s in stages),
                   checkpoint_wall_s=info["checkpoint_wall_s"],
                   engine=profile.name, engine_version=profile.version, engine_threads=threads,
                   resumed_after_layer=resumed_after[0] if resumed_after else None,
                   reproducible=irreproducible is None, not_reproducible_because=irreproducible)
    write_json_atomic(workdir / SPECIMEN_SUMMARY, summary)
    return summary


def packer_for(spec: SpecimenSpec, engine: Engine) -> Engine:
    """The engine that builds ``spec``: ``engine`` itself when it is the packer (a test's stand-in
    engine included), else the packer's own module."""
    return engine if engine.name == spec.packer else get_engine(spec.packer)


def specimen_key(spec: SpecimenSpec, material: Material, options: ModelOptions, engine: Engine,
                 profile: EngineProfile) -> str:
    """A specimen's identity: its spec and exactly the parameters its deck receives."""
    params = engine.specimen_params(spec, material, options, loose_layers(spec))
    return state_hash({"specimen": spec.to_dict(), "deck": params, "engine": profile.name,
                       "engine_version": profile.version, "deck_digest": deck_digest(profile.name)})


def packer_and_key(run_spec: RunSpec, engine: Engine,
                   profile: EngineProfile) -> tuple[Engine, EngineProfile, str]:
    """The packer of ``run_spec``'s specimen, its profile and the specimen's identity (``engine``
    and ``profile`` are the test stage's)."""
    packer = packer_for(run_spec.specimen, engine)
    packer_profile = profile if packer.name == profile.name else packer.profile()
    return packer, packer_profile, specimen_key(run_spec.specimen, run_spec.material,
                                                run_spec.options, packer, packer_profile)


def cached_specimen(run_spec: RunSpec, engine: Engine, profile: EngineProfile,
                    cache: Path) -> tuple[Path, float]:
    """The compacted specimen of ``run_spec`` in ``cache``, built once and shared by every test,
    sigma3 and campaign that needs it (a file lock keeps concurrent workers from building twice).
    Also returns the engine seconds spent building it in this call (0 on a cache hit)."""
    engine, profile, key = packer_and_key(run_spec, engine, profile)
    final = cache / key
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / f".{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        status = read_status(final)
        if status is None or status.get("status") != "done":
            summary = prepare_specimen(run_spec.specimen, final, run_spec.material,
                                       run_spec.options, engine, run_spec.timeout_s)
            return final, summary["engine_process_s"]
    return final, 0.0


def holds_inputs_of(directory: Path, spec: SpecimenSpec, material: Material,
                    options: ModelOptions, engine: Engine) -> bool:
    """Whether ``directory`` holds exactly the deck inputs ``engine`` renders for this specimen."""
    return same_inputs(directory, engine.specimen_inputs(spec, material, options, loose_layers(spec)))


def check_built_specimen(run_spec: RunSpec, engine: Engine, source: Path) -> None:
    """Refuse a specimen directory that is unfinished or was built from other inputs than
    ``run_spec`` would render (H, profile, seed, material, model options, engine deck)."""
    engine = packer_for(run_spec.specimen, engine)
    status = read_status(source)
    if status is None or status.get("status") != "done":
        raise InputError("specimen", str(source), "a directory holding a finished specimen "
                         "(written by 'rfca specimen --out DIR')")
    if not holds_inputs_of(source, run_spec.specimen, run_spec.material, run_spec.options, engine):
        raise InputError("specimen", str(source), "a specimen built with this run's H, profile, "
                         "seed, material and model options by this rfca version")


def prepare_specimen(spec: SpecimenSpec, out: Path, material: Material | None = None,
                     options: ModelOptions | None = None, engine: Engine | None = None,
                     timeout_s: float = 7200.0, progress: Progress | None = None,
                     threads: int = 1) -> dict:
    """Build a specimen alone into ``out`` (used to check the paper-size packings); a finished
    specimen of the same inputs there is returned as it is."""
    validate.number("threads", threads, 1, os.cpu_count() or 1, integer=True)
    engine = packer_for(spec, engine) if engine is not None else get_engine(spec.packer)
    material, options, out = material or Material(), options or ModelOptions(), Path(out)
    status = read_status(out)
    if status is None:
        check_unclaimed(out)
    elif status.get("status") == "done":
        if not holds_inputs_of(out, spec, material, options, engine):
            raise InputError("out", str(out), "a new directory or one holding this same specimen "
                             "(it holds a specimen built from other inputs)")
        return read_summary(out)
    profile = engine.profile()
    previous = stopped_attempts(out)   # they keep their layer checkpoints
    staging = staging_dir(out)
    mark_running(staging)
    try:
        summary = build_specimen(spec, material, options, engine, profile, staging, timeout_s,
                                 progress, previous, threads)
    except BaseException as exc:
        raise end_failed_attempt(staging, out, exc, {}, specimen_progress(engine))
    end_attempt(staging, out, {"status": "done"})
    return summary


def provide_specimen(run_spec: RunSpec, engine: Engine, profile: EngineProfile, workdir: Path,
                     cache: Path | None = None, built: Path | None = None,
                     previous: Sequence[Path] = (), progress: Progress | None = None) -> float:
    """A run's specimen stage, into ``workdir``: a copy of the specimen ``built`` beforehand
    (checked by ``check_built_specimen``) or of the one in ``cache``, else one built there that
    resumes the specimens of the run's stopped attempts (``previous``); ``engine`` and
    ``profile`` are the test stage's. Returns the engine seconds it took in this call."""
    if built is not None:
        shutil.copytree(built, workdir)
        return 0.0
    if cache is not None:
        cached, seconds = cached_specimen(run_spec, engine, profile, Path(cache))
        shutil.copytree(cached, workdir)
        return seconds
    packer = packer_for(run_spec.specimen, engine)
    return build_specimen(run_spec.specimen, run_spec.material, run_spec.options, packer,
                          packer.profile(), workdir, run_spec.timeout_s, progress,
                          previous)["engine_process_s"]
