"""One run end to end: specimen stage, test stage, validators, parsing, a self-describing directory.

The run is built in a staging directory beside its final place and renamed into place when it is
done or has failed, so a finished run is never half-written and a failed one keeps its log.
"""
from __future__ import annotations

import fcntl
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

from . import __version__, outputs, specimen, validate, vtk
from .engines import get_engine
from .engines.base import COMPLETION_MARKER, PROGRESS_MARKER, Engine, EngineProfile
from .errors import EngineFailed, InputError, ParseError
from .materials import Material, ModelOptions
from .runspec import RunSpec, deck_digest, state_hash
from .specimen import SpecimenSpec
from .workspace import (RUNNING_FILE, SPEC_FILE, STATUS_FILE, check_unclaimed, checkpoint_time,
                        end_attempt, mark_running, read_status, staging_dir, stopped_attempts,
                        without_nan, write_json_atomic, write_text_atomic)

LOG_FILE = "engine.log"
SPECIMEN_SUMMARY = "specimen.json"   # written once a specimen is finished and checked
STAGES_FILE = "stages.json"   # the specimen decks that finished: threads and engine seconds
LOG_TAIL_LINES = 30
PROGRESS_POLL_S = 2.0
Progress = Callable[[dict], None]


def execute(argv: list[str], workdir: Path, timeout_s: float, log_name: str = LOG_FILE,
            progress: Progress | None = None) -> float:
    """Run the engine in ``workdir``, its output to the log; raise EngineFailed on any failure.
    ``progress`` receives each progress record the deck logs. Returns the engine's wall time (s)."""
    started = time.time()
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    log_path = workdir / log_name
    if shutil.which("setpriv"):
        # the engine dies with its caller: a killed campaign leaves no orphan engine behind
        argv = ["setpriv", "--pdeathsig", "KILL", "--", *argv]
    with open(log_path, "w") as log:
        proc = subprocess.Popen(argv, cwd=workdir, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        try:
            code = _wait(proc, log_path, timeout_s, progress)
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            raise EngineFailed(f"timeout after {timeout_s:g} s", str(workdir), log_tail(log_path))
        except BaseException:
            _kill_group(proc)
            raise
    text = log_path.read_text(errors="replace")
    if code == 3 or "RFCA_NAN" in text:
        raise EngineFailed("the simulation produced NaN", str(workdir), log_tail(log_path))
    if code == 4 or "RFCA_ESCAPED" in text:
        raise EngineFailed("a disc escaped the compaction box (unstable compaction)", str(workdir),
                           log_tail(log_path))
    if code != 0:
        raise EngineFailed(f"engine exited with code {code}", str(workdir), log_tail(log_path))
    if COMPLETION_MARKER not in text:
        raise EngineFailed("the deck did not reach its completion marker", str(workdir),
                           log_tail(log_path))
    return time.time() - started


def _kill_group(proc: subprocess.Popen) -> None:
    """Kill the engine's whole process group (mpirun's ranks too), which may have ended already
    (an interruption can come from the last progress record of a deck that has exited)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def _wait(proc: subprocess.Popen, log_path: Path, timeout_s: float,
          progress: Progress | None) -> int:
    """Wait for the engine, handing the progress records of its log to ``progress`` as they come."""
    if progress is None:
        return proc.wait(timeout=timeout_s)
    deadline = time.monotonic() + timeout_s
    pending = ""
    with open(log_path, errors="replace") as log:
        while True:
            try:
                code = proc.wait(timeout=max(0.0, min(PROGRESS_POLL_S, deadline - time.monotonic())))
            except subprocess.TimeoutExpired:
                if time.monotonic() >= deadline:
                    raise
                code = None
            *lines, pending = (pending + log.read()).split("\n")
            for line in lines:
                if line.startswith(PROGRESS_MARKER):
                    progress(json.loads(line[len(PROGRESS_MARKER):]))
            if code is not None:
                return code


def log_tail(path: Path, lines: int = LOG_TAIL_LINES) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except FileNotFoundError:
        return ""


def check_outputs(workdir: Path, expected: list[str], params: dict) -> None:
    """Validators before parsing: expected files exist; the deck's echo equals what was asked."""
    missing = [f for f in expected if not (workdir / f).exists()]
    if missing:
        raise EngineFailed(f"missing outputs: {', '.join(missing)}", str(workdir),
                           log_tail(workdir / LOG_FILE))
    try:
        echo = json.loads((workdir / "echo.json").read_text())
    except json.JSONDecodeError as exc:
        raise EngineFailed(f"the deck's parameter echo is not JSON ({exc})", str(workdir),
                           log_tail(workdir / LOG_FILE)) from exc
    asked = json.loads(json.dumps(params))
    if echo != asked:
        diff = sorted(k for k in set(echo) | set(asked) if echo.get(k) != asked.get(k))
        raise EngineFailed(f"the deck's parameter echo differs from the spec in {diff}",
                           str(workdir))


def write_inputs(workdir: Path, files: dict[str, str]) -> None:
    workdir.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (workdir / name).write_text(text)


def same_inputs(directory: Path, inputs: dict[str, str]) -> bool:
    """Whether ``directory`` holds exactly these rendered input files."""
    return all((directory / name).is_file() and (directory / name).read_text() == text
               for name, text in inputs.items())


def resume_checkpoint(workdir: Path, inputs: dict[str, str], names: list[str],
                      previous: Sequence[Path], stage_files: Sequence[str] = ()) -> Path | None:
    """Copy what the earlier attempt that got furthest with exactly these inputs left into
    ``workdir``, so the build resumes from it: the outputs of its finished decks
    (``stage_files``) and its newest checkpoint inside a deck (``names``); returns that attempt."""
    usable = [old for old in previous
              if build_progress(old, names, stage_files) > -math.inf and same_inputs(old, inputs)]
    if not usable:
        return None
    newest = max(usable, key=lambda old: build_progress(old, names, stage_files))
    present = [n for n in stage_files if (newest / n).is_file()]
    if checkpoint_time(newest, names) > -math.inf:
        present += names
    for name in present:   # through a temporary name: an interrupted copy is no checkpoint
        shutil.copy2(newest / name, workdir / f".{name}.copy")
        os.replace(workdir / f".{name}.copy", workdir / name)
    return newest


def build_progress(directory: Path, names: Sequence[str], stage_files: Sequence[str]) -> float:
    """When a build's newest checkpoint or finished deck's output was saved (-inf: neither)."""
    saved = [(directory / n).stat().st_mtime for n in stage_files if (directory / n).is_file()]
    return max([checkpoint_time(directory, names), *saved])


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
            return json.loads((workdir / SPECIMEN_SUMMARY).read_text())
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
    loose = specimen.loose_layers(spec)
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
    if not (workdir / specimen.PACKING_FILE).is_file():   # the file every test deck reads
        specimen.write_packing(workdir / specimen.PACKING_FILE, packing)
    summary = specimen.summarize(packing, spec, info["height_m"] * 1e3)
    specimen.check_counts(summary)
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


def stages(run_spec: RunSpec) -> list[tuple[str, str]]:
    """A run's pipeline, the one place that knows it: each stage with the engine that runs it.
    The specimen stage leaves an engine-neutral packing (specimen.PACKING_FILE), so any packer
    feeds the test engine."""
    return [("specimen", run_spec.specimen.packer), ("test", run_spec.engine)]


def packer_for(spec: SpecimenSpec, engine: Engine) -> Engine:
    """The engine that builds ``spec``: ``engine`` itself when it is the packer (a test's stand-in
    engine included), else the packer's own module."""
    return engine if engine.name == spec.packer else get_engine(spec.packer)


def specimen_key(spec: SpecimenSpec, material: Material, options: ModelOptions, engine: Engine,
                 profile: EngineProfile) -> str:
    """A specimen's identity: its spec and exactly the parameters its deck receives."""
    params = engine.specimen_params(spec, material, options, specimen.loose_layers(spec))
    return state_hash({"specimen": spec.to_dict(), "deck": params, "engine": profile.name,
                       "engine_version": profile.version, "deck_digest": deck_digest(profile.name)})


def run_specimen(run_spec: RunSpec, engine: Engine,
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
    engine, profile, key = run_specimen(run_spec, engine, profile)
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


def check_built_specimen(run_spec: RunSpec, engine: Engine, source: Path) -> None:
    """Refuse a specimen directory that is unfinished or was built from other inputs than
    ``run_spec`` would render (H, profile, seed, material, model options, engine deck)."""
    engine = packer_for(run_spec.specimen, engine)
    status = read_status(source)
    if status is None or status.get("status") != "done":
        raise InputError("specimen", str(source), "a directory holding a finished specimen "
                         "(written by 'rfca specimen --out DIR')")
    inputs = engine.specimen_inputs(run_spec.specimen, run_spec.material, run_spec.options,
                                    specimen.loose_layers(run_spec.specimen))
    if not same_inputs(source, inputs):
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
        inputs = engine.specimen_inputs(spec, material, options, specimen.loose_layers(spec))
        if not same_inputs(out, inputs):
            raise InputError("out", str(out), "a new directory or one holding this same specimen "
                             "(it holds a specimen built from other inputs)")
        return json.loads((out / SPECIMEN_SUMMARY).read_text())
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


def end_failed_attempt(staging: Path, out: Path, exc: BaseException, record: dict,
                       progress: Callable[[Path], float | tuple[float, float]]) -> BaseException:
    """Record why the attempt at ``out`` stopped and put it in place (workspace.end_attempt);
    returns the exception for the caller to raise, an engine or parse failure naming ``out``.
    An unforeseen error is recorded as what it was; Ctrl-C or a kill as 'interrupted'."""
    if isinstance(exc, (EngineFailed, ParseError)):
        reason = exc.reason if isinstance(exc, EngineFailed) else str(exc)
        tail = exc.log_tail if isinstance(exc, EngineFailed) else ""
        failure, raised = {"reason": reason, "log_tail": tail}, EngineFailed(reason, str(out), tail)
    elif isinstance(exc, (KeyboardInterrupt, SystemExit)):
        failure, raised = {"reason": "interrupted"}, exc
    else:
        failure, raised = {"reason": f"{type(exc).__name__}: {exc}"}, exc
    end_attempt(staging, out, {"status": "failed", **failure, **record}, progress)
    if raised is not exc:
        raised.__cause__ = exc
    return raised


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
    """How far an attempt at a run got: its specimen (specimen_progress), then its test stage's
    newest checkpoint (-inf without one)."""
    built, names = specimen_progress(packer, "specimen"), engine.checkpoint_files()
    return lambda attempt: (built(attempt), checkpoint_time(attempt, names))


def run_test(run: RunSpec, engine: Engine, profile: EngineProfile, workdir: Path,
             previous: Sequence[Path] = (), progress: Progress | None = None) -> dict:
    """Bond, load and parse; writes curve.csv, contacts_<label>.csv, cracks.csv, vtk/, result.json.
    The test resumes from the newest checkpoint an attempt in ``previous`` saved with the same
    deck; ``progress`` receives the deck's loading records."""
    files = engine.test_inputs(run)
    write_inputs(workdir, files)
    resume_checkpoint(workdir, files, engine.checkpoint_files(), previous)
    deck = next(iter(files))
    seconds = execute(engine.argv(profile, deck, run.test_threads), workdir, run.timeout_s,
                      progress=progress)
    check_outputs(workdir, engine.expected_test_files(), engine.test_params(run))
    raw = engine.read_outputs(workdir)
    cracks = outputs.cracks_table(raw.breaks, raw.particles)
    curve = outputs.curve_table(raw.curve, cracks)
    if len(curve) < 3:
        raise ParseError(f"{workdir}: the curve has {len(curve)} records; at least 3 are needed")
    contacts = {label: outputs.contacts_table(df, raw.particles) for label, df in raw.contacts.items()}
    curve.to_csv(workdir / "curve.csv", index=False)
    cracks.to_csv(workdir / "cracks.csv", index=False)
    for label, df in contacts.items():
        df.to_csv(workdir / f"contacts_{label}.csv", index=False)
    vtk.write_snapshots(workdir / "vtk", raw, cracks)
    result = outputs.result_record(raw, curve, contacts, cracks, run.loading.test, run.specimen.seed)
    result["sigma3_MPa"] = run.loading.sigma3_MPa
    result["fine_fraction"] = run.specimen.fine_fraction
    result["rfca_version"] = __version__
    result["engine_process_s"] = seconds
    result["test_threads"] = run.test_threads
    return result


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
    previous = [p / "specimen" for p in attempts]
    staging = staging_dir(out)
    spec_record = dict(run_spec.to_dict(), run_hash=run_spec.run_hash(), rfca_version=__version__)
    write_text_atomic(staging / SPEC_FILE, json.dumps(spec_record, indent=1, sort_keys=True) + "\n")
    mark_running(staging)
    started = time.time()
    try:
        if specimen_dir is not None:
            shutil.copytree(specimen_dir, staging / "specimen")
            specimen_s = 0.0
        elif specimen_cache is None:
            specimen_s = build_specimen(run_spec.specimen, run_spec.material, run_spec.options,
                                        packer, packer.profile(), staging / "specimen",
                                        run_spec.timeout_s, progress, previous)["engine_process_s"]
        else:
            cached, specimen_s = cached_specimen(run_spec, engine, profile, Path(specimen_cache))
            shutil.copytree(cached, staging / "specimen")
        result = run_test(run_spec, engine, profile, staging, attempts, progress)
        result.update(reproducibility(
            packer, engine, json.loads((staging / "specimen" / SPECIMEN_SUMMARY).read_text()),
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
