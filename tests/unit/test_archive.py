"""A set of archived runs is one .tar.xz file: runs appended as they end come back whole, a kill
while one is added leaves the file as it was, the same runs make the same bytes, and each record
set committed in docs/ restores its runs."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rfca import archive, results
from rfca.errors import InputError

DOCS = Path(__file__).resolve().parents[2] / "docs"
SETS = sorted(DOCS.rglob(f"*{archive.SUFFIX}"))


def members(i: int) -> dict[str, bytes]:
    status = json.dumps({"status": "done", "run_hash": f"run{i:02d}"}).encode()
    return {"status.json": status, "result.json": b'{"peak_MPa": %d}' % i,
            "uct.py": b"# a deck of a few kB that differs between runs in one number\n" * 50
            + b"rate = %d\n" % i}


def test_runs_appended_one_by_one_come_back_whole_and_compact_to_the_bytes_of_one_write(
        tmp_path):
    one_by_one, at_once = tmp_path / "a.tar.xz", tmp_path / "b.tar.xz"
    runs = {f"run{i:02d}": members(i) for i in range(6)}
    for h, m in runs.items():
        archive.add(one_by_one, {h: m})
    assert archive.archived(one_by_one) == set(runs)
    assert archive.read(one_by_one) == runs
    assert archive.read(one_by_one, {"run03"}) == {"run03": runs["run03"]}
    streams = one_by_one.stat().st_size
    archive.compact(one_by_one)
    archive.add(at_once, runs)
    # one stream shares the decks' compression, and the same runs give the same bytes
    assert one_by_one.read_bytes() == at_once.read_bytes()
    assert one_by_one.stat().st_size < streams
    assert not list(tmp_path.glob(".*partial*"))


def test_a_kill_while_a_run_is_added_leaves_the_archive_as_it_was(tmp_path):
    path = tmp_path / "set.tar.xz"
    archive.add(path, {"run00": members(0)})
    before = path.read_bytes()
    # kill -9 the adding process right after it wrote its new file, before the rename
    code = (f"import os, rfca.archive as a, tests.unit.test_archive as t\n"
            f"os.replace = lambda *_: os.kill(os.getpid(), 9)\n"
            f"a.add(a.Path({str(path)!r}), {{'run01': t.members(1)}})\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode == -9
    assert path.read_bytes() == before and archive.archived(path) == {"run00"}


@pytest.mark.parametrize("given", ["runs", "runs.tar.gz", "runs.zip"])
def test_an_archive_that_is_not_a_tar_xz_file_is_refused_naming_the_flag(tmp_path, given):
    (tmp_path / "runs").mkdir()
    with pytest.raises(InputError, match=r"--archive.*\.tar\.xz"):
        archive.check_path("--archive", tmp_path / given)


@pytest.mark.parametrize("path", SETS, ids=[str(p.relative_to(DOCS)) for p in SETS])
def test_every_committed_set_of_runs_restores_its_runs(path, tmp_path):
    """Each committed set reads back: every run's records parse and its archive.json lists what
    it holds; its smallest run restores as a finished run directory."""
    sets = archive.read(path)
    assert sets
    for run_hash, files in sets.items():
        record = json.loads(files[archive.ARCHIVE_FILE])
        assert record["run_hash"] == run_hash
        assert set(record["kept"]) == set(files) - {archive.ARCHIVE_FILE}
        assert json.loads(files["status.json"])["status"] == "done"
        assert "peak_MPa" in json.loads(files["result.json"])
    smallest = min(sets, key=lambda h: sum(map(len, sets[h].values())))
    archive.restore_members(sets[smallest], results.run_dir(tmp_path, smallest))
    assert results.run_state(tmp_path, smallest)[0] == "done"
    assert os.path.getsize(path) < 20e6   # a record set stays small enough to commit


def test_the_records_have_their_sets_of_runs():
    assert len(SETS) >= 5


def test_the_records_stay_small_enough_to_clone_in_seconds():
    """docs/contributing.md: docs/ at most 30 MB in at most 2,000 files (the files git tracks)."""
    listed = subprocess.run(["git", "ls-files", "-z", "docs"], cwd=DOCS.parent, capture_output=True,
                            check=True).stdout.decode().split("\0")
    files = [DOCS.parent / name for name in listed if name and (DOCS.parent / name).is_file()]
    assert len(files) <= 2000
    assert sum(p.stat().st_size for p in files) <= 30e6
