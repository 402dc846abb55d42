from pathlib import Path

import pytest

from rfca import campaign
from rfca.errors import InputError

CAMPAIGNS = Path(__file__).resolve().parents[2] / "campaigns"

GOOD = """
[campaign]
engine = "yade"
profile = "tiny"
tests = ["triaxial", "uct"]
fine_fractions = [0.3, 0.6]
sigma3_MPa = [0.0, 0.2, 0.4]
seeds = [1]
"""


def write(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", sorted(p.name for p in CAMPAIGNS.glob("*.toml")))
def test_shipped_campaigns_are_valid(name):
    camp = campaign.load(CAMPAIGNS / name)
    assert camp.run_specs()


@pytest.mark.parametrize("changed", ["yade.py", "outputs.py", "specimen.py", "uct.py.j2"])
def test_a_run_made_or_read_by_other_code_has_another_identity(changed, monkeypatch):
    from rfca import runspec
    spec = campaign.parse(__import__("tomllib").loads(GOOD)).run_specs()[0]
    runspec.deck_digest.cache_clear()
    before = spec.run_hash()
    read = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes",
                        lambda p: read(p) + (b"# edited" if p.name == changed else b""))
    runspec.deck_digest.cache_clear()
    try:
        assert spec.run_hash() != before
    finally:
        monkeypatch.undo()
        runspec.deck_digest.cache_clear()
    assert spec.run_hash() == before


def test_expansion_is_one_run_per_point():
    camp = campaign.parse(__import__("tomllib").loads(GOOD))
    specs = camp.run_specs()
    assert len(specs) == 2 * (3 + 1)
    assert len({s.run_hash() for s in specs}) == len(specs)
    triaxial = [s for s in specs if s.loading.test == "triaxial"]
    assert sorted({s.loading.sigma3_MPa for s in triaxial}) == [0.0, 0.2, 0.4]


@pytest.mark.parametrize("edit, key, allowed", [
    (("fine_fractions = [0.3, 0.6]", "fine_fractions = [0.3, 1.2]"), "campaign.fine_fractions[]", "(0, 1)"),
    (("fine_fractions = [0.3, 0.6]", "fine_fractions = [0.0, 0.6]"), "campaign.fine_fractions[]", "(0, 1)"),
    (("sigma3_MPa = [0.0, 0.2, 0.4]", "sigma3_MPa = [0.0, -0.2]"), "campaign.sigma3_MPa[]", "[0, 50] MPa"),
    (("sigma3_MPa = [0.0, 0.2, 0.4]", "sigma3_MPa = [0.2, 0.2]"), "campaign.sigma3_MPa", "duplicate"),
    (("fine_fractions = [0.3, 0.6]", "fine_fractions = [0.3, 0.3]"), "campaign.fine_fractions", "duplicate"),
    (('engine = "yade"', 'engine = "pfc"'), "campaign.engine", "one of yade"),
    (('profile = "tiny"', 'profile = "tiny"\nthreads = 4'), "campaign.threads", "one of the keys"),
    (('profile = "tiny"', 'profile = "tiny"\ntest_threads = 0'), "campaign.test_threads",
     "[1, "),
    (('profile = "tiny"', 'profile = "tiny"\nfit_bootstrap = -10'), "campaign.fit_bootstrap",
     "[0, 100000]"),
    (("seeds = [1]", 'seeds = ["1"]'), "campaign.seeds[]", "an integer"),
    (("seeds = [1]", "seeds = 1"), "campaign.seeds", "a non-empty list"),
    (('tests = ["triaxial", "uct"]', 'tests = ["shear"]'), "campaign.tests[]", "one of uct"),
    (("seeds = [1]", 'seeds = [1]\nspecimens = "each"'), "campaign.specimens",
     "one of shared, per_run"),
])
def test_bad_campaign_values_name_file_key_and_allowed(tmp_path, edit, key, allowed):
    path = write(tmp_path, GOOD.replace(*edit))
    with pytest.raises(InputError) as err:
        campaign.load(path)
    message = str(err.value)
    assert str(path) in message and key in message and allowed in message, message


@pytest.mark.parametrize("extra, key, allowed", [
    ("[material]\nbond_tensile_strength_MPa = -1\n", "material.bond_tensile_strength_MPa", "[0, 1000] MPa"),
    ("[material]\ncolour = 'red'\n", "material.colour", "one of the keys"),
    ("[options]\nbond_area_law = 'sphere'\n", "options.bond_area_law", "pfc2d, yade"),
    ("[options]\nrolling_resistance = 'yes'\n", "options.rolling_resistance", "true or false"),
    ("[loading]\nsigma3_MPa = 0.3\n", "loading.sigma3_MPa", "one of the keys"),
    ("[specimen]\nporosity = 'dense'\n", "specimen.porosity", "a number"),
    ("[loading.uct]\ndensity_scaling = 0\n", "loading.uct.density_scaling", "[1, "),
    ("[loading.uct]\nsigma3_MPa = 0.3\n", "loading.uct.sigma3_MPa", "one of the keys"),
    ("[loading.shear]\ndensity_scaling = 2\n", "loading.shear", "[loading.<test>]"),
    ("[gravity]\ng = 9.81\n", "[gravity]", "[campaign]"),
])
def test_bad_sections_are_refused(tmp_path, extra, key, allowed):
    path = write(tmp_path, GOOD + extra)
    with pytest.raises(InputError) as err:
        campaign.load(path)
    assert key in str(err.value) and allowed in str(err.value), str(err.value)


def test_per_run_specimens_give_every_run_its_own_packing_and_keep_the_replicate_seed():
    import tomllib
    from rfca import results
    from rfca.runspec import RunSpec
    text = GOOD.replace("seeds = [1]", "seeds = [1, 2]")
    shared = campaign.parse(tomllib.loads(text)).run_specs()
    explicit = campaign.parse(tomllib.loads(text + 'specimens = "shared"\n')).run_specs()
    own = campaign.parse(tomllib.loads(text + 'specimens = "per_run"\n')).run_specs()
    # shared: the 4 runs at one H and seed on one packing, identities as without the key
    assert len({(s.specimen.fine_fraction, s.specimen.seed) for s in shared}) == 2 * 2
    assert [s.run_hash() for s in explicit] == [s.run_hash() for s in shared]
    # per run: 16 runs on 16 packings, each labelled by its replicate seed
    assert len({s.specimen for s in own}) == len(own) == len(shared)
    assert [s.seed for s in own] == [s.seed for s in shared] == [s.specimen.seed for s in shared]
    assert not {s.specimen.seed for s in own} & {1, 2}
    table = results.results_table(Path("/nonexistent"), own)
    assert sorted(table["seed"].unique()) == [1, 2]
    assert all(RunSpec.from_dict(s.to_dict()) == s and RunSpec.from_dict(s.to_dict()).run_hash()
               == s.run_hash() for s in own)
    # a condition's packing is its own in any campaign holding it: one cache entry
    alone = campaign.parse(tomllib.loads(GOOD.replace('["triaxial", "uct"]', '["uct"]')
                                         + 'specimens = "per_run"\n')).run_specs()
    assert {s.specimen for s in alone} <= {s.specimen for s in own}


def test_a_loading_table_for_one_test_sets_its_keys_for_that_test_only():
    camp = campaign.parse(__import__("tomllib").loads(
        GOOD + "[loading]\ndensity_scaling = 2.0\nfast_rate_factor = 2.0\n"
        "[loading.uct]\nfast_rate_factor = 1.0\n"))
    loading = {s.loading.test: s.loading for s in camp.run_specs()}
    assert (loading["uct"].density_scaling, loading["uct"].fast_rate_factor) == (2.0, 1.0)
    assert (loading["triaxial"].density_scaling, loading["triaxial"].fast_rate_factor) == (2.0, 2.0)


def test_missing_required_key(tmp_path):
    path = write(tmp_path, GOOD.replace("seeds = [1]\n", ""))
    with pytest.raises(InputError, match="campaign.seeds"):
        campaign.load(path)


def test_toml_syntax_error_names_the_file(tmp_path):
    path = write(tmp_path, "[campaign\nengine = ")
    with pytest.raises(InputError, match="TOML syntax"):
        campaign.load(path)


def test_test_threads_reach_every_run_and_leave_its_identity_alone():
    one = campaign.parse(__import__("tomllib").loads(GOOD)).run_specs()
    two = campaign.parse(__import__("tomllib").loads(
        GOOD.replace('profile = "tiny"', 'profile = "tiny"\ntest_threads = 2'))).run_specs()
    assert {s.test_threads for s in two} == {2}
    assert [s.run_hash() for s in one] == [s.run_hash() for s in two]


def test_the_archive_keeps_drawn_tables_for_one_run_per_h_a_uct_first():
    from rfca import archive
    specs = campaign.parse(__import__("tomllib").loads(GOOD.replace("seeds = [1]", "seeds = [1, 2]"))).run_specs()
    drawn = [s for s in specs if s.run_hash() in archive.drawn_runs(specs)]
    assert sorted(s.specimen.fine_fraction for s in drawn) == [0.3, 0.6]
    assert {(s.loading.test, s.specimen.seed) for s in drawn} == {("uct", 1)}
    triaxial = [s for s in specs if s.loading.test == "triaxial"]
    assert {(s.loading.sigma3_MPa, s.specimen.seed)
            for s in triaxial if s.run_hash() in archive.drawn_runs(triaxial)} == {(0.0, 1)}


def test_restore_only_without_an_archive_is_refused_before_anything_is_written(tmp_path, capsys):
    from rfca import cli
    out = tmp_path / "c"
    assert cli.main(["campaign", str(CAMPAIGNS / "smoke.toml"), "--out", str(out),
                     "--restore-only"]) != 0
    assert "--archive" in capsys.readouterr().err and not out.exists()


def test_only_h_outside_the_campaign_is_refused_before_anything_is_written(tmp_path, capsys):
    from rfca import cli
    out = tmp_path / "c"
    assert cli.main(["campaign", str(CAMPAIGNS / "smoke.toml"), "--out", str(out),
                     "--only-H", "0.3,0.5"]) != 0
    err = capsys.readouterr().err
    assert "--only-H" in err and "0.5" in err and "[0.3, 0.6]" in err and not out.exists()


def test_test_threads_overrides_the_campaign_file_within_the_machines_cores(tmp_path, capsys,
                                                                           monkeypatch):
    import os

    import pandas as pd

    from rfca import cli, executor
    out = tmp_path / "c"
    assert cli.main(["campaign", str(CAMPAIGNS / "smoke.toml"), "--out", str(out),
                     "--test-threads", str((os.cpu_count() or 1) + 1)]) != 0
    assert "--test-threads" in capsys.readouterr().err and not out.exists()
    seen = []
    monkeypatch.setattr(executor, "run_campaign", lambda camp, *a, **k: seen.append(camp)
                        or pd.DataFrame({"status": []}))
    paper = CAMPAIGNS / "paper_uct.toml"   # two threads per test in the file
    assert {s.test_threads for s in campaign.load(paper).run_specs()} == {2}
    assert cli.main(["campaign", str(paper), "--out", str(out), "--test-threads", "1",
                     "--progress", "quiet"]) == 0
    assert {s.test_threads for s in seen[0].run_specs()} == {1}


def test_ctrl_c_ends_with_what_to_do_not_a_traceback(tmp_path, capsys, monkeypatch):
    from rfca import cli, executor

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(executor, "run_campaign", interrupted)
    assert cli.main(["campaign", str(CAMPAIGNS / "smoke.toml"), "--out", str(tmp_path / "c"),
                     "--progress", "quiet"]) == 130
    assert "rerun the same command to resume" in capsys.readouterr().err


def test_the_embedded_pool_hands_its_quiet_housekeeping_to_the_worker_processes():
    import dask

    from rfca.executor import QUIET_DASK, RunPool
    with RunPool(workers=1) as pool:
        seen = pool.client().run(lambda: {k: dask.config.get(k) for k in QUIET_DASK})
    assert list(seen.values()) == [QUIET_DASK]
    assert dask.config.get("distributed.worker.profile.enabled") is True   # put back on exit


def test_a_measured_campaign_is_written_from_its_toml_and_a_campaign_changed_in_code_is_refused(
        tmp_path):
    from dataclasses import replace
    from rfca import measured
    data = tmp_path / "measured.csv"
    data.write_text("fine_fraction,sigma3_MPa,test,quantity,value\n0.3,0,uct,peak_MPa,1.2\n")
    lab = measured.read(data)
    base = campaign.load(write(tmp_path, GOOD + "\n[options]\nfine_stiffness_factor = 1.2\n"))
    text = campaign.measured_campaign_toml(base, lab, (1, 2), {"material": {
        "bond_modulus_MPa": 700.0}}, "cal", "measured.csv", "# calibrated\n")
    (tmp_path / "cal.toml").write_text(text)
    again = campaign.load(tmp_path / "cal.toml")
    assert again.material.bond_modulus_MPa == 700.0 and again.options.fine_stiffness_factor == 1.2
    assert again.tests == ("uct",) and again.fine_fractions == (0.3,) and again.seeds == (1, 2)
    changed = replace(base, options=replace(base.options, fine_stiffness_factor=1.5))
    resampled = replace(base, specimens="per_run")   # other packings: other numbers
    for stale in (changed, resampled, replace(base, source="")):   # or built in code: no TOML
        with pytest.raises(ValueError, match="differs from the TOML it was read from"):
            campaign.measured_campaign_toml(stale, lab, (1,), {}, "cal", "measured.csv", "")
