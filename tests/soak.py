"""Kill a campaign's whole process group (kill -9) at random moments of chosen stages and rerun it
after each kill: the machinery of tests/engine/test_soak.py and bench/soak.py."""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

from rfca import results
from tests.conftest import fewer_steps_toml

BIN = Path(sys.executable).parent
STAGES = ("start", "layer", "seating", "test", "after")   # "start": no engine running yet
POLL_S = 0.05


def launch(campaign_file: Path, out: Path) -> subprocess.Popen:
    """`rfca campaign` in a process group of its own (its engines die with it: pdeathsig)."""
    return subprocess.Popen([str(BIN / "rfca"), "campaign", str(campaign_file), "--out", str(out),
                             "--progress", "quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def engine_dirs(out: Path) -> list[Path]:
    """Working directories of the YADE processes working below ``out``."""
    found = subprocess.run(["pgrep", "-f", "/usr/bin/yade"], capture_output=True, text=True)
    dirs = []
    for pid in found.stdout.split():
        try:
            cwd = Path(os.readlink(f"/proc/{pid}/cwd"))
        except OSError:
            continue
        if str(cwd).startswith(str(out) + os.sep):
            dirs.append(cwd)
    return dirs


def last_progress(log: Path) -> dict | None:
    try:
        lines = [line for line in log.read_text(errors="replace").splitlines()
                 if line.startswith("RFCA_PROGRESS ")]
        return json.loads(lines[-1][len("RFCA_PROGRESS "):]) if lines else None
    except (OSError, json.JSONDecodeError):
        return None


def _deck_started(log: Path) -> bool:
    try:
        return "Running script" in log.read_text(errors="replace")   # YADE's line before the deck
    except OSError:
        return False


def stage(out: Path, n_runs: int, n_layers: int) -> str:
    """What the campaign in ``out`` does now: compacting a layer, seating, testing, fitting and
    reporting once every run is done ("after"), or none of these yet ("start")."""
    seen = set()
    for d in engine_dirs(out):
        if d.parent.name != "specimens":
            seen.add("test")
            continue
        if not _deck_started(d / "engine.log"):
            seen.add("start")   # YADE itself is starting
            continue
        record = last_progress(d / "engine.log") or {"stage": "compaction", "layer": 0}
        compacting = record["stage"] in ("compaction", "resumed") and record["layer"] < n_layers
        seen.add("layer" if compacting else "seating")
    for name in ("layer", "seating", "test", "start"):
        if name in seen:
            return name
    done = sum(1 for p in (out / "runs").glob("*/status.json") if '"done"' in p.read_text()) \
        if (out / "runs").is_dir() else 0
    return "after" if n_runs and done == n_runs else "start"


WORKING = ("layer", "seating", "test", "after")   # a kill target: any stage but the start


def kill_in(proc: subprocess.Popen, out: Path, target: str | tuple[str, ...], delay_s: float,
            n_runs: int, n_layers: int, timeout_s: float = 600.0) -> str | None:
    """Wait until the campaign is in stage ``target`` (or one of several; "any": at once), then
    ``delay_s`` more, then kill its process group; returns the stage it was in when killed, None
    if it ended first."""
    deadline = time.monotonic() + timeout_s
    targets = (target,) if isinstance(target, str) else target
    while "any" not in targets and stage(out, n_runs, n_layers) not in targets:
        if proc.poll() is not None or time.monotonic() > deadline:
            break
        time.sleep(POLL_S)
    time.sleep(delay_s)
    seen = stage(out, n_runs, n_layers)
    if proc.poll() is not None:
        return None
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    for _ in range(200):   # the engines die with their worker (pdeathsig)
        if not engine_dirs(out):
            break
        time.sleep(POLL_S)
    return seen


def soak(campaign_file: Path, out: Path, kills: list[tuple[str | tuple[str, ...], float]],
         timeout_s: float = 1500.0) -> list[str]:
    """Run the campaign into ``out``, killed once per (stage, delay) of ``kills`` and rerun after
    each, then to its end; returns the stage of each kill that landed."""
    plan_runs, n_layers = 0, None
    landed = []
    for target, delay in kills:
        proc = launch(campaign_file, out)
        if n_layers is None:
            plan_runs, n_layers = _plan_size(out, proc)
        seen = kill_in(proc, out, target, delay, plan_runs, n_layers)
        if seen is None:
            break   # it finished before this kill
        landed.append(seen)
    proc = launch(campaign_file, out)
    log, _ = proc.communicate(timeout=timeout_s)
    if proc.returncode != 0:
        raise RuntimeError(f"the resumed campaign failed:\n{log[-3000:]}")
    return landed


def _plan_size(out: Path, proc: subprocess.Popen) -> tuple[int, int]:
    """Runs in the campaign's plan and layers of its specimens (it writes the plan first)."""
    while not (out / results.PLAN_FILE).exists() and proc.poll() is None:
        time.sleep(POLL_S)
    specs = results.read_plan(out)
    return len(specs), max(s.specimen.n_layers for s in specs)


def stage_kills(rng: random.Random) -> list[tuple[str, float]]:
    """One kill at a random moment of each stage that can be killed, in the order a campaign
    meets them: a compacted layer, the seating, the test, the fits and report (bench/soak.py
    soaks many kills at random moments, round after round)."""
    return [("layer", rng.uniform(0.0, 0.4)), ("seating", rng.uniform(0.0, 0.4)),
            ("test", rng.uniform(0.0, 4.0)), ("after", rng.uniform(0.0, 1.0))]


def differences(clean: Path, resumed: Path) -> list[str]:
    """What differs between two finished campaigns: results.csv column by column, the fits and
    the curves (empty when they are equal)."""
    a, b = pd.read_csv(clean / "results.csv"), pd.read_csv(resumed / "results.csv")
    out = [] if list(a.columns) == list(b.columns) and len(a) == len(b) else ["results.csv shape"]
    for column in a.columns:
        if column in b.columns and len(a) == len(b) and not a[column].equals(b[column]):
            out.append(f"results.csv column {column}: {a[column].tolist()} != {b[column].tolist()}")
    if json.loads((clean / "fits.json").read_text()) != json.loads((resumed / "fits.json").read_text()):
        out.append("fits.json")
    if not pd.read_parquet(clean / "curves.parquet").equals(pd.read_parquet(resumed / "curves.parquet")):
        out.append("curves.parquet")
    return out


# what records how the work went rather than what it found: wall times, and specimens built by
# one evaluation (a kill can move a build into the evaluation that resumes it)
HOW_IT_WENT = ("wall_s", "evaluation_wall_s", "specimens_built")


def findings(record):
    """A diagnosis.json or calibration.json without HOW_IT_WENT, through dicts and lists."""
    if isinstance(record, dict):
        return {k: findings(v) for k, v in record.items() if k not in HOW_IT_WENT}
    if isinstance(record, list):
        return [findings(v) for v in record]
    return record


def differing_keys(clean: Path, resumed: Path) -> list[str]:
    """The top-level keys whose findings differ between two result files (empty: equal)."""
    a, b = (findings(json.loads(Path(p).read_text())) for p in (clean, resumed))
    return sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))


def killed_and_rerun(argv: list[str], out: Path, delays: list[float],
                     timeout_s: float = 3600.0) -> tuple[list[float], subprocess.CompletedProcess]:
    """Run ``argv`` (an rfca command writing into ``out``) in a process group of its own, kill
    the whole group (kill -9) ``delay`` seconds after each launch and launch it again, then let
    the last launch finish; returns the delays at which a kill landed (a launch that finished
    first ends the kills) and the finished process."""
    landed = []
    for delay in delays:
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        try:
            proc.wait(timeout=delay)
            break
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            landed.append(delay)
        for _ in range(200):   # the engines die with their worker (pdeathsig)
            if not engine_dirs(out):
                break
            time.sleep(POLL_S)
    final = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s,
                           start_new_session=True)
    return landed, final


ROOT = Path(__file__).resolve().parents[1]
DIAGNOSIS_EFFECT = "fine_bond_strength"


def diagnosis_setting(root: Path, params: tuple[str, ...] = ()) -> list[str]:
    """A small twin diagnosis: uniaxial tests on tiny specimens at three H, two seeds, with the
    certified fewer steps (tests/conftest.py FEWER_STEPS), one effect tried (the fine bond
    strength) and the base parameters ``params`` (--param texts; default: rfca's for the peak and
    the modulus, 36 runs in all); its "measured" data are
    rfca's own runs with a weaker fine bond (0.5) on seeds 100 and 101 plus 3% noise. Writes the
    base campaign and the data into ``root``; returns `rfca diagnose` without --out."""
    from dataclasses import replace

    from rfca import campaign, diagnose, effects
    from rfca.executor import RunPool
    base_file = root / "base.toml"
    base_file.write_text(fewer_steps_toml(ROOT / "campaigns" / "diagnose_tiny.toml", tests=["uct"]))
    base = campaign.load(base_file)
    hidden = effects.effect(DIAGNOSIS_EFFECT).options(0.5, base.options)
    measured = root / "measured.csv"
    if not measured.exists():
        with RunPool() as pool:
            data = diagnose.twin_measurements(replace(base, options=hidden), (100, 101),
                                              ("peak_MPa", "E_gauge_MPa"), 0.03, 0,
                                              root / "truth", pool, root / "truth-specimens")
        data.to_csv(measured, index=False)
    return [str(BIN / "rfca"), "diagnose", "--measured", str(measured), "--campaign",
            str(base_file), "--effects", DIAGNOSIS_EFFECT, "--seeds", "2",
            *(a for text in params for a in ("--param", text))]

