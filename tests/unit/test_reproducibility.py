"""How a run's reproducibility is decided and shown (the engine runs are in tests/engine)."""
import pandas as pd

from rfca import report, runner
from rfca.engines.liggghts import Liggghts
from rfca.engines.yade import Yade
from rfca.results import RESULT_COLUMNS


def test_one_thread_is_reproducible_and_more_threads_say_why_not():
    assert runner.reproducibility(Yade(), Yade(), {"engine_threads": 1}) == {
        "reproducible": True, "not_reproducible_because": None}
    many = runner.reproducibility(Yade(), Yade(), {"engine_threads": 2})
    assert many["reproducible"] is False
    assert many["not_reproducible_because"].startswith("specimen run on 2 engine threads")


def test_a_packing_on_more_mpi_ranks_is_not_reproducible_and_the_test_stage_is_judged_apart():
    assert runner.reproducibility(Liggghts(), Yade(), {"engine_threads": 1})["reproducible"]
    many = runner.reproducibility(Liggghts(), Yade(), {"engine_threads": 2}, test_threads=2)
    assert many["reproducible"] is False
    why = many["not_reproducible_because"]
    assert why.startswith("specimen packed on 2 MPI ranks") and "; test run on 2 engine threads" in why


def test_the_report_marks_runs_that_are_not_reproducible():
    rows = [dict(run_hash=h, test="uct", fine_fraction=0.3, sigma3_MPa=0.0, status="done",
                 reason="", inertial_number_max=1e-5, axial_strain_at_peak=0.01,
                 reproducible=exact, not_reproducible_because=why)
            for h, exact, why in (("aaa", True, None), ("bbb", False, "specimen run on 2 engine "
                                                          "threads, which sum ..."))]
    rows.append(dict(rows[0], run_hash="ccc", status="pending", reproducible=None))
    table = pd.DataFrame(rows).reindex(columns=RESULT_COLUMNS)
    marked = [w for w in report.warnings_for(table, {}) if "reproducible" in w]
    assert marked == ["run bbb (uct, H = 0.3, sigma3 = 0 MPa) is not reproducible to the byte: "
                      "specimen run on 2 engine threads, which sum ..."]
