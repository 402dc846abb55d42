"""Diagnosis without an engine: the whole workflow on an analytic stand-in for the DEM whose
effects have known signatures and whose seeds scatter as tiny specimens do (12% per run, the
same specimens at every point), so that naming, false positives and confounding can be counted
over many trials; and inputs refused before any run."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rfca import campaign, diagnose, effects, measured, mixture
from rfca.errors import InputError
from rfca.runspec import state_hash

BASE = Path(__file__).resolve().parents[2] / "campaigns" / "diagnose_tiny.toml"
SEED_SCATTER = 0.12      # relative, per run: a tiny specimen's
CHAOS = 0.01             # what is not shared between two points on the same specimen


UNIVERSE = [0]   # which set of specimens the seeds stand for: one per trial, so trials are independent


def stand_in(spec) -> dict[str, float]:
    """peak_MPa and E_gauge_MPa of one run: power laws of the base parameters, each effect with
    its own signature over test and H (binder dilution and fine bond strength alike, as in the
    DEM), times the specimen's own scatter (a function of its seed, the same at every point)."""
    m, o, t = spec.material, spec.options, spec.loading.test
    h, seed = spec.specimen.fine_fraction, spec.specimen.seed
    confined = t == "triaxial"
    log_peak = (0.8 * math.log(m.bond_tensile_strength_MPa / 0.3)
                + (0.3 * math.log(m.bond_cohesion_MPa / 1.5) if t != "tension" else 0.0)
                + (0.02 * (m.friction_angle_deg - 30) if confined else 0.0)
                - 0.05 * math.log(m.bond_modulus_MPa / 296.0) - 0.6 * (h - 0.3))
    log_e = 0.9 * math.log((m.bond_modulus_MPa + 75.0) / 371.0) + 0.1 * h
    if t != "tension":
        log_peak += 0.012 * o.platen_friction_deg * (1.5 if t == "uct" else 0.7)
    if o.rolling_resistance:
        log_peak += (0.6 if confined else 0.2) * o.rolling_strength
    log_e += 1.0 * h * math.log(o.fine_stiffness_factor)
    log_peak -= o.binder_dilution_exponent * 0.9 * (h - 0.3)
    if o.bond_strength_weibull_modulus:
        log_peak -= 0.6 / o.bond_strength_weibull_modulus
    log_peak += 1.3 * (h - 0.25) * math.log(o.fine_bond_strength_factor)
    log_peak -= 3.0 * o.porosity_change(h) * (2.0 if t == "tension" else 1.0)
    log_e -= 8.0 * o.porosity_change(h)
    rng = np.random.default_rng([UNIVERSE[0], seed, round(1000 * h), len(t),
                                 round(10 * spec.loading.sigma3_MPa)])
    shared = SEED_SCATTER * rng.standard_normal(2)
    # seeded by the run's identity without the deck digests (editing deck code leaves it alone)
    # and without the bond model's keys: the stand-in models one bond, and its scatter stays that
    # of the specimens its power was measured on
    point = spec.state_point()
    point.pop("deck_digest")
    point.pop("packer_digest", None)
    for key in ("bond_model", "bond_moment_factor", "bond_radius_multiplier", "contact_release",
                "genesis_porosity"):
        point["options"].pop(key)
    chaos = CHAOS * np.random.default_rng(int(state_hash(point), 16) % 2**32).standard_normal(2)
    return {"peak_MPa": (1.0 if t == "uct" else 0.12 if t == "tension" else 2.4)
            * math.exp(log_peak + shared[0] + chaos[0]),
            "E_gauge_MPa": 350.0 * math.exp(log_e + shared[1] + chaos[1])}


def fake_run_specs(specs, out, pool, cache, retries) -> pd.DataFrame:
    return pd.DataFrame([{"test": s.loading.test, "fine_fraction": s.specimen.fine_fraction,
                          "sigma3_MPa": s.loading.sigma3_MPa, "seed": s.specimen.seed,
                          "status": "done", "run_hash": s.run_hash(), **stand_in(s)}
                         for s in specs])


@pytest.fixture(autouse=True)
def no_engine(monkeypatch):
    monkeypatch.setattr(diagnose, "run_specs", fake_run_specs)
    monkeypatch.setattr(diagnose.Diagnosis, "draw", lambda self, summary: None)
    monkeypatch.setattr("rfca.report.build", lambda *a, **k: None)


@pytest.fixture(scope="module")
def base() -> campaign.Campaign:
    return campaign.load(BASE)


def twin_file(tmp_path: Path, base, hidden: dict[str, float], trial: int) -> Path:
    """Measured data from the stand-in with hidden effects, on other seeds than the diagnosis',
    plus 3% measurement noise."""
    from dataclasses import replace
    options = base.options
    for name, value in hidden.items():
        options = effects.effect(name).options(value, options)
    truth = replace(base, options=options)
    seeds = tuple(range(100 + 10 * trial, 104 + 10 * trial))
    data = diagnose.twin_measurements(truth, seeds, ("peak_MPa", "E_gauge_MPa"), 0.03, trial,
                                      tmp_path, None, tmp_path)
    path = tmp_path / f"twin-{trial}.csv"
    data.to_csv(path, index=False)
    return path


def diagnose_twin(tmp_path, base, hidden, trial, effect_names=None) -> dict:
    UNIVERSE[0] = trial
    out = tmp_path / f"d{trial}"
    out.mkdir()
    problem = diagnose.problem_from(twin_file(out, base, hidden, trial), base, effect_names,
                                    None, 4)
    return diagnose.Diagnosis(problem, out / "diagnosis").run(say=lambda _: None)


@pytest.mark.parametrize("hidden, value, tried", [
    ("fine_stiffness", 0.5, None), ("density_by_H", -0.1, None),
    ("fine_bond_strength", 0.6, "platen_friction,fine_stiffness,fine_bond_strength,density_by_H")])
def test_a_hidden_effect_is_named_and_the_held_out_gap_shrinks(tmp_path, base, hidden, value,
                                                               tried):
    named, found = [], 0
    for trial in range(10):
        s = diagnose_twin(tmp_path, base, {hidden: value}, trial, tried)
        named.append(s["named_effect"])
        found += hidden in (s["named_effect"], *s["not_separable_from"])
        if s["named_effect"] == hidden:
            assert s["gap_after"] < s["gap_before"]
            c = next(c for c in s["candidates"] if c["effect"] == hidden)
            lo, hi = c["interval_95"]
            assert lo <= c["value"] <= hi
    # the stand-in's power at these sizes: a miss is mostly "none", rarely a look-alike
    assert named.count(hidden) >= 7 and found >= 8, (named, found)


def test_an_effect_the_base_parameters_mimic_is_not_named_and_is_said_to_be_absorbed(tmp_path,
                                                                                     base):
    # platen friction raises the uniaxial and triaxial peaks alike at every H: with one
    # confining stress, the bond cohesion and friction angle make the same change
    s = diagnose_twin(tmp_path, base, {"platen_friction": 15.0}, 0)
    c = next(c for c in s["candidates"] if c["effect"] == "platen_friction")
    assert c["absorbed_by_base"] > 0.9 and s["named_effect"] != "platen_friction"


def test_no_effect_names_none_in_most_trials(tmp_path, base):
    named = [diagnose_twin(tmp_path, base, {}, trial)["named_effect"] for trial in range(20)]
    assert sum(n is not None for n in named) <= 1, named


def test_binder_dilution_and_fine_bond_strength_are_not_separable(tmp_path, base):
    # a binder dilution whose fine-bond look-alike lies well inside its plausible range
    s = diagnose_twin(tmp_path, base, {"binder_dilution": 0.6}, 0,
                      "binder_dilution,fine_bond_strength,platen_friction")
    assert {s["named_effect"], *s["not_separable_from"]} == {"binder_dilution",
                                                             "fine_bond_strength"}
    assert "not separable" in s["verdict"]


def test_a_diagnosis_writes_its_record_and_a_campaign_with_the_effect(tmp_path, base):
    s = diagnose_twin(tmp_path, base, {"fine_stiffness": 0.55}, 3)
    out = tmp_path / "d3" / "diagnosis"
    for key in ("disagreements", "candidates", "named_effect", "not_separable_from",
                "gap_before", "gap_after", "runs"):
        assert key in s
    assert s["runs"] <= sum(s["planned_runs"].values())
    # the softer fines lower the modulus most at H = 0.5
    worst = max(s["disagreements"], key=lambda d: abs(d["gap_pct"]) if d["quantity"] ==
                "E_gauge_MPa" else 0)
    assert worst["fine_fraction"] == 0.5 and worst["direction"] == "simulation high"
    toml = campaign.load(out / "with_effect.toml")
    assert toml.options.fine_stiffness_factor == pytest.approx(s["with_effect"]["point"]["effect_value"])
    assert 0.5 <= toml.options.fine_stiffness_factor <= 0.77
    assert toml.seeds == (1, 2, 3, 4) and set(toml.tests) == {"uct", "tension", "triaxial"}
    again = diagnose.Diagnosis(diagnose.problem_from(out / "measured.csv", base, None, None, 4),
                               out).run(say=lambda _: None)
    assert {k: again[k] for k in ("named_effect", "gap_before", "gap_after")} == \
        {k: s[k] for k in ("named_effect", "gap_before", "gap_after")}


def test_an_effect_fitted_outside_its_physical_range_is_implausible_and_not_named(tmp_path,
                                                                                  base):
    # fly-ash discs stiffer than quartz ones: the data ask for it, the grain moduli do not
    s = diagnose_twin(tmp_path, base, {"fine_stiffness": 2.0}, 4)
    c = next(c for c in s["candidates"] if c["effect"] == "fine_stiffness")
    assert c["significant"] and c["value"] > 1.0 and c["bound"] == "cut"
    assert c["physical"] == [0.2, 1.0] and "outside its physical range 0.2 .. 1" in c["implausible"]
    assert s["named_effect"] != "fine_stiffness"
    assert "fine_stiffness" not in s["not_separable_from"]
    if s["named_effect"] is None:
        assert "fine_stiffness" in s["verdict"] and "implausible" in s["verdict"]
    assert "implausible: fine_stiffness = " in diagnose.summary_text(s)
    import json
    record = json.loads((tmp_path / "d4" / "diagnosis" / "diagnosis.json").read_text())
    assert next(c for c in record["candidates"] if c["effect"] == "fine_stiffness")["implausible"]


def test_a_prior_pulls_a_fit_beyond_its_range_to_the_penalized_optimum_and_charges_it():
    ones, zeros = np.ones(6), np.zeros(6)
    # the data ask for x = 1 (precision 6); the prior is flat on [-2, 0] with tails of sd 0.17
    s = diagnose.Surrogate(base=zeros, A=ones[:, None], var_a=zeros[:, None], noise=ones,
                           target=ones, columns=["x"], bounds=(np.array([-2.0]), np.array([2.0])),
                           priors={0: (-2.0, 0.0, 0.17)})
    x, _ = s.fit([0], ones.astype(bool))
    assert x[0] == pytest.approx(6 / (6 + 0.17**-2), rel=1e-6)
    assert s.prior_penalty(x, [0]) == pytest.approx((x[0] / 0.17) ** 2)
    from dataclasses import replace
    inside = replace(s, target=-ones)   # a value the range holds is not pulled
    x, _ = inside.fit([0], ones.astype(bool))
    assert x[0] == pytest.approx(-1.0) and inside.prior_penalty(x, [0]) == 0.0


def test_a_measured_knob_is_fitted_as_data_and_the_base_pays_its_misfit():
    ones, zeros = np.ones(6), np.zeros(6)
    # the rows ask for x = 1 (precision 6); the knob is measured at -1 +- 0.5 (precision 4)
    s = diagnose.Surrogate(base=zeros, A=ones[:, None], var_a=zeros[:, None], noise=ones,
                           target=ones, columns=["x"], bounds=(np.array([-2.0]), np.array([2.0])),
                           priors={0: (-1.0, -1.0, 0.5)})
    x, _ = s.fit([0], ones.astype(bool))
    assert x[0] == pytest.approx((6 * 1 - 4 * 1) / (6 + 4))   # the precision-weighted mean
    assert s.prior_penalty(x, [0]) == pytest.approx(((x[0] + 1) / 0.5) ** 2)
    assert s.prior_penalty(np.zeros(1), [0]) == pytest.approx(4.0)   # the off value's misfit


def test_a_base_parameter_that_moved_nothing_absorbs_no_part_of_an_effect():
    from types import SimpleNamespace
    # the second base parameter is inert (its screening runs equal the base's: a zero column);
    # the effect moves the second row only, which neither parameter can make
    a = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    zeros = np.zeros(4)
    s = diagnose.Surrogate(base=zeros, A=a, var_a=np.zeros_like(a), noise=zeros + 1,
                           target=zeros, columns=["p1", "p2", "e"],
                           bounds=(np.full(3, -2.0), np.full(3, 2.0)))
    problem = SimpleNamespace(parameters=("p1", "p2"), effects=(SimpleNamespace(name="e"),))
    assert diagnose.absorbed_by_base(problem, s)["e"] == pytest.approx(0.0, abs=1e-12)


def test_laboratory_densities_measure_the_porosity_slope_of_density_by_H(base):
    lab = Path(__file__).resolve().parents[2] / "campaigns" / "data" / "lab_uct_cui2025.csv"
    problem = diagnose.problem_from(lab, base, "density_by_H,fine_stiffness", None, 3)
    evidence = problem.evidence()
    assert list(evidence) == ["density_by_H"]   # the only effect whose knob densities measure
    assert (evidence["density_by_H"]["slope"], evidence["density_by_H"]["se"]) == pytest.approx(
        mixture.porosity_slope([0.1, 0.2, 0.3, 0.4, 0.5], [2.188, 2.235, 2.245, 2.244, 2.277]))
    assert problem.identity()["evidence"] == evidence
    # densities that the grain densities cannot hold are refused before any run, naming them
    with pytest.raises(InputError, match="density_g_cm3"):
        diagnose.problem_from(lab, base, "density_by_H", None, 3, measured.Conversion(1.0, 1.0))
    assert diagnose.problem_from(lab, base, "fine_stiffness", None, 3,
                                 measured.Conversion(1.0, 1.0)).evidence() == {}
    # the surrogate's prior for it is the measurement (lo = hi, its se), in probe strengths
    rng = np.random.default_rng(1)
    rows, k = len(problem.table), len(problem.seeds)
    def obs(shift):
        return diagnose.Observation({}, shift + 0.1 * rng.standard_normal((rows, k)), [], None)
    s = diagnose.build_surrogate(problem, obs(0.0), [obs(0.1) for _ in problem.parameters],
                                 [obs(0.1), obs(0.1)])
    col = len(problem.parameters) + [e.name for e in problem.effects].index("density_by_H")
    m, se = evidence["density_by_H"]["slope"], evidence["density_by_H"]["se"]
    probe = effects.effect("density_by_H").probe
    assert s.priors == {col: pytest.approx((m / probe, m / probe, se / abs(probe)))}


def test_bad_inputs_are_refused_before_any_run(tmp_path, base):
    f = twin_file(tmp_path, base, {}, 0)
    with pytest.raises(InputError, match="effect.*one of platen_friction"):
        diagnose.problem_from(f, base, "platen_friction,magic", None, 4)
    with pytest.raises(InputError, match="--seeds"):
        diagnose.problem_from(f, base, None, None, 1)
    one_h = tmp_path / "one_h.csv"
    pd.read_csv(f).query("fine_fraction == 0.3 and test == 'uct'").to_csv(one_h, index=False)
    with pytest.raises(InputError, match="3 or more conditions and 2 or more H"):
        diagnose.problem_from(one_h, base, None, None, 4)
    problem = diagnose.problem_from(f, base, None, None, 4)
    with pytest.raises(InputError, match="--budget-runs.*at least"):
        diagnose.Diagnosis(problem, tmp_path / "d").run(budget_runs=10, say=lambda _: None)
    assert not (tmp_path / "d").exists()


def test_a_directory_holding_only_content_addressed_stores_can_be_claimed(tmp_path, base):
    f = twin_file(tmp_path, base, {}, 0)
    problem = diagnose.problem_from(f, base, "fine_stiffness", None, 4)
    seeded = tmp_path / "seeded"
    (seeded / "runs" / "0123456789abcdef").mkdir(parents=True)
    (seeded / "specimens").mkdir()
    assert diagnose.Diagnosis(problem, seeded).run(say=lambda _: None)["runs"] > 0
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="new or empty directory"):
        diagnose.Diagnosis(problem, other).run(say=lambda _: None)


def test_the_diagnosis_figure_and_report_section_draw_from_the_record(tmp_path, base):
    from rfca import report
    s = diagnose_twin(tmp_path, base, {"fine_stiffness": 0.55}, 3)
    figs, tables = report.diagnosis_blocks(s, tmp_path)
    assert (tmp_path / "diagnosis.png").stat().st_size > 10_000
    assert "fine_stiffness" in tables[0]["html"] and "(base refit)" in tables[0]["html"]
    assert figs[0]["caption"].startswith("Diagnosis: " + s["verdict"])
    assert "detectable_size_pct" in tables[0]["html"]


def test_the_analytic_power_is_the_rate_at_which_the_likelihood_ratio_test_names_the_effect(
        tmp_path, base):
    from dataclasses import replace
    UNIVERSE[0] = 0
    problem = diagnose.problem_from(twin_file(tmp_path, base, {}, 0), base,
                                    "binder_dilution,fine_stiffness,platen_friction", None, 4)

    def obs(point, rows=None, tests=None, seeds=None):
        return diagnose.observe(problem, point, tmp_path, None, tmp_path, rows, tests, seeds)

    # independent rows (no design effect, no correlation): the ratio is then exactly chi-square
    s = replace(diagnose.screen(problem, obs(problem.base_point()), obs), design_effect=1.0,
                correlation=None)
    col = len(problem.parameters) + [e.name for e in problem.effects].index("binder_dilution")
    sizes = (0.0, 0.15, 0.4)
    analytic = diagnose.detectability(problem, s, sizes)["binder_dilution"]
    rng = np.random.default_rng(1)
    for size in sizes:
        t = diagnose.size_strength(s, col, size)
        hits = 0
        for _ in range(150):
            target = s.base + s.A[:, col] * t + np.sqrt(s.noise) * rng.standard_normal(len(s.base))
            c = next(c for c in diagnose.candidates(problem, replace(s, target=target))
                     if c["effect"] == "binder_dilution")
            hits += c["p_value_corrected"] < diagnose.ALPHA
        assert hits / 150 == pytest.approx(analytic["power"][f"{size:g}"], abs=0.12), size
    # more power needs less noise: the reduction asked for is where the power reaches POWER
    assert analytic["power"]["0.4"] > analytic["power"]["0.15"] > analytic["power"]["0"]
    size90 = analytic["detectable_size"]
    assert diagnose.detectability(problem, s, (size90,))["binder_dilution"]["power"][
        f"{size90:g}"] == pytest.approx(diagnose.POWER, abs=0.01)


def test_the_gap_beyond_the_noise_floor_is_what_a_named_effect_removes(tmp_path, base):
    s = diagnose_twin(tmp_path, base, {"fine_stiffness": 0.5}, 4)
    assert s["named_effect"] == "fine_stiffness"
    floor = s["noise_floor_pct"]
    assert s["gap_excess_before"] == pytest.approx(math.sqrt(s["gap_before"]**2 - floor**2))
    # the excess shrinks by more than the raw gap does: the floor is left to both
    assert s["gap_excess_shrink"] > s["gap_shrink"] > 0
    # in noise units too: the held-out chi-square beyond its expectation shrinks
    assert s["chi2_excess_before"] > s["chi2_excess_after"] >= 0
    assert s["chi2_excess_shrink"] == pytest.approx(
        1 - s["chi2_excess_after"] / s["chi2_excess_before"])
    assert "beyond it" in diagnose.summary_text(s) and "noise units" in diagnose.summary_text(s)


def test_the_held_out_chi2_beyond_its_expectation_estimates_the_squared_gap_in_noise_units():
    rng = np.random.default_rng(5)
    sd = np.array([0.04] * 6 + [0.11] * 6)        # tension E rows and UCT peak rows, say
    gap = np.array([0.08] * 6 + [0.0] * 6)        # two noise sd on each precise row
    design = 1.1

    def excess(shift):
        r = shift + sd * rng.standard_normal((4000, 12))
        return np.array([diagnose.excess_chi2(float(np.sum(x**2 / sd**2)) / design, 12, design)
                         for x in r])
    # what the gap adds to the chi-square, sum (gap / sd)^2 = 24, over the design effect
    assert excess(gap).mean() == pytest.approx(24 / design, rel=0.1)
    # noise alone: only the clipped upper tail of chi2(12) - 12 is left (about 0.4 sd)
    assert excess(0.0).mean() < 0.25 * excess(gap).mean()
    # the same 8% gap on the noisy rows instead is worth a seventh as much
    assert excess(gap[::-1]).mean() < 0.3 * excess(gap).mean()


def test_the_rows_of_one_specimen_correlate_and_a_shared_pattern_is_inflated_a_contrast_not():
    from types import SimpleNamespace
    rng = np.random.default_rng(3)
    hs, kinds, seeds, rho = (0.1, 0.3, 0.5), ("E_gauge_MPa", "peak_MPa"), 400, 0.7
    table = pd.DataFrame([{"test": "uct", "sigma3_MPa": 0.0, "quantity": q, "fine_fraction": h}
                          for h in hs for q in kinds])
    logs = np.concatenate([rng.multivariate_normal([0, 0], [[1, rho], [rho, 1]], seeds).T
                           for _ in hs])
    corr = diagnose.row_correlation(SimpleNamespace(table=table), logs)
    assert corr[0, 1] == pytest.approx(rho, abs=0.08) and corr[0, 2] == 0.0
    assert diagnose.design_effect(SimpleNamespace(table=table), corr) == pytest.approx(
        1 + corr[0, 1])
    zeros = np.zeros(6)
    s = diagnose.Surrogate(base=zeros, A=zeros[:, None], var_a=zeros[:, None], noise=zeros + 1,
                           target=zeros, columns=["x"], bounds=(zeros[:1], zeros[:1] + 1),
                           correlation=corr)
    same, contrast = np.array([1, 1, 0, 0, 0, 0.0]), np.array([1, -1, 0, 0, 0, 0.0])
    assert s.inflation(same) == pytest.approx(1 + corr[0, 1])
    assert s.inflation(contrast) == 1.0   # never below independent rows


def default_mechanics(base: campaign.Campaign) -> campaign.Campaign:
    """The base with the default [options]: the parallel bond, its contacts not released."""
    from dataclasses import replace
    from rfca.materials import ModelOptions
    return replace(base, options=ModelOptions())


def test_the_default_plan_on_the_default_mechanics_leaves_out_what_it_cannot_take(tmp_path, base):
    default = default_mechanics(base)
    f = twin_file(tmp_path, default, {}, 0)
    problem = diagnose.problem_from(f, default, None, None, 4)
    assert [e.name for e in problem.effects] == [e.name for e in effects.EFFECTS
                                                 if e.name != "density_by_H"]
    (left,) = problem.not_tried
    assert left["effect"] == "density_by_H" and left["admitted_by"] == {"contact_release": True}
    assert left["reason"].startswith("contact_release = False is refused (allowed: true with "
                                     "bond_model = 'parallel'")
    assert effects.refusal_text(left).endswith("[options] contact_release = true in the base "
                                               "campaign admits it")
    # the setting it names admits it: all seven are tried
    from dataclasses import replace
    released = replace(default, options=replace(default.options, contact_release=True))
    admitted = diagnose.problem_from(f, released, None, None, 4)
    assert admitted.effects == effects.EFFECTS and admitted.not_tried == ()


def test_an_explicit_request_the_base_cannot_take_is_still_refused(tmp_path, base):
    default = default_mechanics(base)
    f = twin_file(tmp_path, default, {}, 0)
    with pytest.raises(InputError, match=r"^--effects = 'density_by_H' is invalid; allowed: "
                       r"effects the base campaign's \[options\] can take: with density_by_H "
                       r"there, contact_release = False is refused"):
        diagnose.problem_from(f, default, "fine_stiffness,density_by_H", None, 4)


def test_a_default_diagnosis_says_which_effects_it_did_not_try_and_why(tmp_path, base):
    summary = diagnose_twin(tmp_path, default_mechanics(base), {}, 0)
    assert [r["effect"] for r in summary["effects_not_tried"]] == ["density_by_H"]
    assert "6 effects tried; not tried" in summary["verdict"] and "density_by_H" in summary["verdict"]
    assert "density_by_H" not in [c["effect"] for c in summary["candidates"]]
    text = diagnose.summary_text(summary)
    assert "density_by_H not tried: with it, contact_release = False is refused" in text
    import json
    written = json.loads((tmp_path / "d0" / "diagnosis" / diagnose.RESULT_FILE).read_text())
    assert written["effects_not_tried"] == summary["effects_not_tried"]
    from rfca import report   # the report's candidates table ends with it and why
    _, (table,) = report.diagnosis_blocks(summary, tmp_path)
    rows = pd.read_csv(tmp_path / f"{table['name']}.csv")
    assert rows["effect"].iloc[-1] == "density_by_H"
    assert rows["not_tried"].iloc[-1] == effects.refusal_text(summary["effects_not_tried"][0])
    assert rows["not_tried"].iloc[:-1].isna().all() and "not tried" in table["caption"]
