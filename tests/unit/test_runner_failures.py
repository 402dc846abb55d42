import json
import os
import sys
from pathlib import Path

import pytest

from rfca import runner, specimen
from rfca.engines.base import EngineProfile
from rfca.engines.yade import Yade
from rfca.errors import EngineFailed, EngineNotFound, InputError
from rfca.runspec import LoadingSpec, RunSpec
from rfca.stages import launch
from rfca.stages import specimen as specimen_stage
from rfca.workspace import publish, read_status, staging_dir, write_json_atomic

FAKE = Path(__file__).resolve().parents[1] / "data" / "fake_engine.py"


class FakeYade(Yade):
    """YADE's decks with a stand-in process: for crash, timeout and NaN handling only."""

    def __init__(self, mode: str) -> None:
        self.mode = mode

    def profile(self) -> EngineProfile:
        return EngineProfile("yade", sys.executable, "2023.02a")

    def argv(self, profile, deck, threads=1):
        return [sys.executable, str(FAKE), self.mode, deck]


def tiny_run(timeout_s=60.0) -> RunSpec:
    return RunSpec(specimen=specimen.profile("tiny").specimen(0.3), loading=LoadingSpec(test="uct"),
                   timeout_s=timeout_s)


@pytest.mark.parametrize("mode, reason", [("crash", "exited with code 1"),
                                          ("nan", "NaN"),
                                          ("incomplete", "completion marker")])
def test_engine_failure_marks_the_run_failed_and_keeps_the_log(tmp_path, mode, reason):
    out = tmp_path / "run"
    with pytest.raises(EngineFailed, match=reason) as err:
        runner.run(tiny_run(), out, engine=FakeYade(mode))
    status = read_status(out)
    assert status["status"] == "failed" and reason in status["reason"]
    assert "fake engine starting" in (out / "specimen" / "engine.log").read_text()
    assert "fake engine starting" in err.value.log_tail
    assert (out / "specimen" / "specimen.py").exists()   # the deck is kept to rerun by hand


def test_timeout_kills_the_engine_and_is_reported(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(EngineFailed, match="timeout after 1 s"):
        runner.run(tiny_run(timeout_s=1.0), out, engine=FakeYade("hang"))
    assert read_status(out)["reason"].startswith("timeout")


def test_a_done_run_is_returned_without_running_the_engine(tmp_path):
    out = tmp_path / "run"
    run_spec = tiny_run()
    done = dict(status="done", peak_MPa=1.0)
    out.mkdir()
    (out / "result.json").write_text(json.dumps(done))
    from dataclasses import replace
    spec_hash = replace(run_spec, engine_version="2023.02a").run_hash()
    write_json_atomic(out / "status.json", {"status": "done", "run_hash": spec_hash})
    # the fake engine would crash if it were started
    assert runner.run(run_spec, out, engine=FakeYade("crash")) == done


def test_a_failed_attempt_never_replaces_a_done_run(tmp_path):
    final = tmp_path / "run"
    final.mkdir()
    (final / "result.json").write_text("{}")
    write_json_atomic(final / "status.json", {"status": "done"})
    staging = staging_dir(final)
    write_json_atomic(staging / "status.json", {"status": "failed", "reason": "crash"})
    publish(staging, final)
    assert read_status(final)["status"] == "done"
    assert not staging.exists()


def test_a_directory_holding_another_run_is_refused(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    write_json_atomic(out / "status.json", {"status": "done", "run_hash": "0123"})
    with pytest.raises(Exception, match="holds run 0123"):
        runner.run(tiny_run(), out, engine=FakeYade("crash"))


def test_missing_engine_names_the_install_command(monkeypatch):
    from rfca.engines import yade
    yade._profile.cache_clear()
    monkeypatch.setenv("PATH", "/nonexistent")
    try:
        with pytest.raises(EngineNotFound, match="apt-get install -y yade"):
            Yade().profile()
    finally:
        yade._profile.cache_clear()


def test_running_and_dead_attempts_are_told_apart(tmp_path):
    from rfca.workspace import remove_dead_staging, staging_alive
    final = tmp_path / "runs" / "abc"
    live, dead = staging_dir(final), staging_dir(final)
    write_json_atomic(live / "running.json", {"pid": os.getpid(), "host": os.uname().nodename})
    child = __import__("subprocess").Popen([sys.executable, "-c", "pass"])
    child.wait()
    write_json_atomic(dead / "running.json", {"pid": child.pid, "host": os.uname().nodename})
    assert staging_alive(live) and not staging_alive(dead)
    remove_dead_staging(final)
    assert live.exists() and not dead.exists()


def test_progress_records_reach_the_caller_while_the_engine_runs(tmp_path, monkeypatch):
    monkeypatch.setattr(launch, "PROGRESS_POLL_S", 0.05)
    records = []
    with pytest.raises(EngineFailed, match="completion marker"):
        launch.execute([sys.executable, str(FAKE), "progress"], tmp_path, 30.0,
                       progress=records.append)
    assert records == [{"layer": 1, "layers": 2}, {"layer": 2, "layers": 2}]


def test_timeout_is_enforced_while_progress_is_followed(tmp_path):
    with pytest.raises(EngineFailed, match="timeout after 1 s"):
        launch.execute([sys.executable, str(FAKE), "hang"], tmp_path, 1.0, progress=print)


def test_a_specimen_from_other_inputs_is_refused_before_any_engine_starts(tmp_path):
    built = tmp_path / "specimen"
    other = specimen.profile("tiny").specimen(0.5)
    loose = specimen.loose_layers(other)
    engine = FakeYade("crash")   # it would fail the run differently if it were started
    launch.write_inputs(built, engine.specimen_inputs(other, tiny_run().material,
                                                      tiny_run().options, loose))
    with pytest.raises(InputError, match="finished specimen"):
        runner.run(tiny_run(), tmp_path / "unfinished", engine=engine, specimen_dir=built)
    write_json_atomic(built / "status.json", {"status": "done"})
    with pytest.raises(InputError, match="built with this run's H, profile, seed"):
        runner.run(tiny_run(), tmp_path / "run", engine=engine, specimen_dir=built)
    assert not (tmp_path / "run").exists()


def test_a_built_specimen_and_a_specimen_cache_together_are_refused(tmp_path):
    with pytest.raises(InputError, match="not both"):
        runner.run(tiny_run(), tmp_path / "run", engine=FakeYade("crash"),
                   specimen_dir=tmp_path / "built", specimen_cache=tmp_path / "cache")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("threads", [0, 1.5, 10_000])
def test_engine_threads_out_of_range_are_refused_before_any_engine_starts(tmp_path, threads):
    with pytest.raises(InputError, match="threads"):
        specimen_stage.prepare_specimen(specimen.profile("tiny").specimen(0.3), tmp_path / "s",
                                        threads=threads)
    assert not (tmp_path / "s").exists()


def test_the_newest_checkpoint_of_the_stopped_attempts_is_resumed(tmp_path):
    inputs = {"specimen.py": "deck", "loose.csv": "discs"}
    names = ["checkpoint.json", "checkpoint.yade.gz"]
    attempts = []
    for name, layer in [("a-older", 3), ("b-newer", 5), ("c-other-deck", 7)]:
        d = tmp_path / name
        launch.write_inputs(d, inputs if layer != 7 else {**inputs, "specimen.py": "changed"})
        for n in names:
            (d / n).write_text(f"layer {layer}")
            os.utime(d / n, (1000 + 10 * layer, 1000 + 10 * layer))
        attempts.append(d)
    work = tmp_path / "new"
    work.mkdir()
    assert launch.resume_checkpoint(work, inputs, names, attempts) == attempts[1]
    assert (work / "checkpoint.json").read_text() == "layer 5"   # not 3, not another deck's 7
    assert launch.resume_checkpoint(work, {"specimen.py": "x"}, names, attempts) is None


def test_a_directory_rfca_did_not_write_is_refused_and_left_alone(tmp_path):
    mine = tmp_path / "mydata"
    mine.mkdir()
    (mine / "notes.txt").write_text("a user's file")
    with pytest.raises(InputError, match="out = .*mydata.*without an rfca status.json"):
        runner.run(tiny_run(), mine, engine=FakeYade("crash"))
    with pytest.raises(InputError, match="without an rfca status.json"):
        specimen_stage.prepare_specimen(tiny_run().specimen, mine, engine=FakeYade("crash"))
    assert [p.name for p in tmp_path.iterdir()] == ["mydata"]   # no attempt was started
    assert (mine / "notes.txt").read_text() == "a user's file"


def _stopped_specimen_attempt(out: Path, engine, spec) -> Path:
    """A killed earlier attempt at ``out`` with the deck inputs of ``spec`` and a layer checkpoint."""
    old = staging_dir(out)
    run_spec = tiny_run()
    launch.write_inputs(old, engine.specimen_inputs(spec, run_spec.material, run_spec.options,
                                                    specimen.loose_layers(spec)))
    for name in engine.checkpoint_files():
        (old / name).write_text("layer 3 of the old attempt")
        os.utime(old / name, (1000, 1000))
    return old


def test_an_attempt_interrupted_before_its_checkpoint_copy_keeps_the_old_checkpoint(tmp_path,
                                                                                     monkeypatch):
    engine, spec, out = FakeYade("crash"), tiny_run().specimen, tmp_path / "specimen"
    old = _stopped_specimen_attempt(out, engine, spec)

    def interrupted(*args):
        raise KeyboardInterrupt
    monkeypatch.setattr(specimen_stage, "resume_checkpoint", interrupted)
    with pytest.raises(KeyboardInterrupt):
        specimen_stage.prepare_specimen(spec, out, engine=engine)
    assert [p for p in tmp_path.iterdir()] == [old]   # the new attempt was discarded
    assert (old / "checkpoint.yade.gz").read_text() == "layer 3 of the old attempt"


def test_an_attempt_that_saved_a_newer_checkpoint_replaces_the_older_one(tmp_path):
    engine, spec, out = FakeYade("checkpoint"), tiny_run().specimen, tmp_path / "specimen"
    old = _stopped_specimen_attempt(out, engine, spec)
    with pytest.raises(EngineFailed, match="exited with code 1"):
        specimen_stage.prepare_specimen(spec, out, engine=engine)
    assert not old.exists() and read_status(out)["status"] == "failed"
    assert (out / "checkpoint.yade.gz").read_text() == "layer 1 of the new attempt"


def test_a_finished_specimen_is_returned_and_one_of_other_inputs_refused(tmp_path):
    engine, spec, out = FakeYade("crash"), tiny_run().specimen, tmp_path / "specimen"
    launch.write_inputs(out, engine.specimen_inputs(spec, tiny_run().material, tiny_run().options,
                                                    specimen.loose_layers(spec)))
    write_json_atomic(out / "specimen.json", {"porosity": 0.17})
    write_json_atomic(out / "status.json", {"status": "done"})
    # the fake engine would crash if it were started
    assert specimen_stage.prepare_specimen(spec, out, engine=engine) == {"porosity": 0.17}
    with pytest.raises(InputError, match="built from other inputs"):
        specimen_stage.prepare_specimen(specimen.profile("tiny").specimen(0.5), out, engine=engine)


def test_an_unforeseen_error_is_recorded_as_what_it_was(tmp_path, monkeypatch):
    def broken(*args):
        raise KeyError("sigma1_Pa")
    monkeypatch.setattr(specimen_stage, "build_specimen", broken)
    with pytest.raises(KeyError):
        runner.run(tiny_run(), tmp_path / "run", engine=FakeYade("crash"))
    assert read_status(tmp_path / "run")["reason"] == "KeyError: 'sigma1_Pa'"


def test_errors_survive_the_trip_to_another_process():
    import pickle
    failed = pickle.loads(pickle.dumps(EngineFailed("timeout after 1 s", "/runs/a", "last line")))
    assert (failed.reason, failed.run_dir, failed.log_tail) == ("timeout after 1 s", "/runs/a",
                                                                "last line")
    bad = pickle.loads(pickle.dumps(InputError("sigma3_MPa", -1, "[0, 0.8] MPa", "c.toml")))
    assert str(bad) == str(InputError("sigma3_MPa", -1, "[0, 0.8] MPa", "c.toml"))


def test_build_progress_names_layers_seating_and_loading_with_estimates(monkeypatch, capsys):
    from rfca import commands
    clock = iter([0.0, 600.0, 1500.0, 2100.0, 2400.0, 3000.0, 3600.0, 4200.0])   # seconds
    monkeypatch.setattr(commands.time, "monotonic", lambda: next(clock))
    show = commands.progress_printer()
    show({"stage": "compaction", "layer": 1, "layers": 2})
    show({"stage": "compaction", "layer": 2, "layers": 2})
    seat = {"stage": "seating", "max_steps": 40000, "wall_stress_Pa": 8e4, "seating_stress_Pa": 5e4}
    show({**seat, "steps": 4000})
    show({"stage": "resumed", "layer": 2, "layers": 2, "seating_steps": 4000})
    show({**seat, "steps": 8000})
    lines = capsys.readouterr().err.splitlines()
    # layer 2 costs twice layer 1 (twice the discs): 10 min for layer 1, 20 min left
    assert lines[0] == "layer 1/2 compacted, 10.0 min elapsed, about 20.0 min left to the last layer"
    assert lines[1].startswith("layer 2/2 compacted, 25.0 min elapsed; seating the packing next")
    # 4,000 steps in 10 min: 36,000 steps left take at most 90 min
    assert lines[2] == ("seating: 4000 steps, wall stress 0.080 MPa (it stops at rest at 0.050 MPa, "
                        "or after 40000 steps: at most 90.0 min left)")
    assert lines[3] == "resumed from an earlier attempt after layer 2/2 and 4000 seating steps"
    assert lines[4].endswith("at most 80.0 min left)")   # rate since the resume: 4,000 in 10 min
    load = {"stage": "loading", "load_Pa": 1.2e6, "peak_Pa": 1.3e6, "max_axial_strain": 0.05}
    show({**load, "steps": 20001, "axial_strain": 0.002})
    show({**load, "steps": 40001, "axial_strain": 0.004})
    lines = capsys.readouterr().err.splitlines()
    # 0.2% strain in 10 min: the 4.6% left to the strain cap take at most 230 min
    assert lines[1] == ("loading: step 40001, axial strain 0.400%, load 1.200 MPa (peak so far "
                        "1.300); it stops on the post-peak drop or at 5.0% strain: at most "
                        "230.0 min left")


def test_a_specimen_finished_by_a_failed_run_is_reused_and_kept(tmp_path):
    out, engine = tmp_path / "run", FakeYade("crash")
    first = staging_dir(out)   # a killed attempt whose specimen was finished before its test
    spec = tiny_run().specimen
    launch.write_inputs(first / "specimen", engine.specimen_inputs(
        spec, tiny_run().material, tiny_run().options, specimen.loose_layers(spec)))
    write_json_atomic(first / "specimen" / "specimen.json", {"porosity": 0.17, "engine_process_s": 9.0})
    with pytest.raises(EngineFailed, match="exited with code 1"):
        runner.run(tiny_run(), out, engine=engine)
    # the test deck ran (and crashed) on the finished specimen; the specimen deck never started
    assert "fake engine starting crash" in (out / "engine.log").read_text()
    assert not (out / "specimen" / "engine.log").exists()
    assert json.loads((out / "specimen" / "specimen.json").read_text())["porosity"] == 0.17
    assert not first.exists()   # the failed attempt, which holds the specimen, replaced it
