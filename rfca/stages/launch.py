"""One engine deck launched and checked, the piece every stage shares: its inputs written, the
newest checkpoint of a stopped attempt with the same inputs resumed, the engine run in its
directory (log, progress records, timeout), and its outputs validated before anything is parsed."""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from ..engines.base import COMPLETION_MARKER, PROGRESS_MARKER
from ..errors import EngineFailed
from ..workspace import checkpoint_time

LOG_FILE = "engine.log"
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
