"""The test stage: the test deck rendered on the specimen's packing (bond, load), resumed from
the newest checkpoint of a stopped attempt with the same deck, run, validated and parsed into the
user tables (curve.csv, contacts_<label>.csv, cracks.csv), vtk/ and the result record."""
from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from .. import __version__, outputs, vtk
from ..engines.base import Engine, EngineProfile
from ..errors import ParseError
from ..runspec import RunSpec
from ..workspace import checkpoint_time
from .launch import Progress, check_outputs, execute, resume_checkpoint, write_inputs


def loading_progress(engine: Engine) -> Callable[[Path], float]:
    """How far the test stage of an attempt got: the time its newest loading checkpoint was saved
    (-inf without one)."""
    names = engine.checkpoint_files()
    return lambda attempt: checkpoint_time(attempt, names)


def run_test(run: RunSpec, engine: Engine, profile: EngineProfile, workdir: Path,
             previous: Sequence[Path] = (), progress: Progress | None = None) -> dict:
    """Bond, load and parse; writes curve.csv, contacts_<label>.csv, cracks.csv, vtk/ and returns
    the result record.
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
    result = outputs.result_record(raw, curve, contacts, cracks, run.loading.test, run.seed)
    result["sigma3_MPa"] = run.loading.sigma3_MPa
    result["fine_fraction"] = run.specimen.fine_fraction
    result["rfca_version"] = __version__
    result["engine_process_s"] = seconds
    result["test_threads"] = run.test_threads
    return result
