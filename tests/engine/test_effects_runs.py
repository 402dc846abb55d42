"""Real tiny YADE runs: every library effect acts in its physical direction, read from what the deck
installed (bond strengths, wall friction, moments, porosity) where a tiny run's peak would be
noise, and from the peak or modulus where the effect is far larger than that noise. All runs share
one packing per H (the effects act in the test stage), from one seed: differences between them are
the effect's, not another packing's."""
from __future__ import annotations

import json
import math
import random
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from rfca import runner, specimen
from rfca.engines import get_engine
from rfca.engines.yade import binder_dilution_factor
from rfca.materials import Material, ModelOptions
from rfca.runspec import LoadingSpec, RunSpec
from rfca.stages.specimen import cached_specimen
from tests.conftest import FEWER_STEPS, requires_yade

pytestmark = [pytest.mark.engine, requires_yade]

NOMINAL_TENSILE, NOMINAL_COHESION = (Material().bond_tensile_strength_MPa,
                                     Material().bond_cohesion_MPa)
# every run with the certified fewer steps (tests/conftest.py FEWER_STEPS): an effect is compared
# with the base at the same loading, and the loading rate is not what these tests test
FULL = LoadingSpec(test="uct", post_peak_drop=0.15, **FEWER_STEPS)        # to just past the peak
SHORT = LoadingSpec(test="uct", max_axial_strain=0.002, **FEWER_STEPS)    # bonding, elastic start
TENSION = LoadingSpec(test="tension", max_axial_strain=0.002, **FEWER_STEPS)


def _run(h: float, loading: LoadingSpec, **options) -> RunSpec:
    return RunSpec(specimen=specimen.profile("tiny").specimen(h, seed=1), loading=loading,
                   options=ModelOptions(**options))


RUNS = {
    "base": _run(0.7, FULL),
    "fine_bond_0.5": _run(0.7, FULL, fine_bond_strength_factor=0.5),
    "binder_1": _run(0.7, FULL, binder_dilution_exponent=1.0),
    "fine_stiffness_2": _run(0.7, FULL, fine_stiffness_factor=2.0),
    "rolling_0.3": _run(0.7, FULL, rolling_resistance=True, rolling_strength=0.3),
    "weibull_3": _run(0.7, SHORT, bond_strength_weibull_modulus=3.0),
    "binder_1_H0.1": _run(0.1, SHORT, binder_dilution_exponent=1.0),
    # density by H compresses or expands before bonding: the parallel bond's contacts released
    "base_H0.3": _run(0.3, SHORT, contact_release=True),
    "binder_1_H0.3": _run(0.3, SHORT, binder_dilution_exponent=1.0, porosity_slope_per_H=0.1,
                          contact_release=True),
    "released": _run(0.7, SHORT, contact_release=True),
    "denser": _run(0.7, SHORT, porosity_slope_per_H=-0.1, contact_release=True),
    "looser": _run(0.7, SHORT, porosity_slope_per_H=0.1, contact_release=True),
    # a tension test has no platens: in the expanded packing no disc touches anything at bonding
    "released_tension": _run(0.7, TENSION, contact_release=True),
    "looser_tension": _run(0.7, TENSION, porosity_slope_per_H=0.1, contact_release=True),
    "platen_40": RunSpec(specimen=specimen.profile("tiny").specimen(0.7, seed=1),
                         loading=LoadingSpec(test="triaxial", sigma3_MPa=0.2,
                                             max_axial_strain=0.002, **FEWER_STEPS),
                         options=ModelOptions(platen_friction_deg=40.0)),
}


@pytest.fixture(scope="module")
def effect_runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("effect_runs")
    cache = root / "specimens"
    engine = get_engine("yade")
    with ThreadPoolExecutor(max_workers=2) as pool:   # the three packings first, two at a time
        list(pool.map(lambda h: cached_specimen(_run(h, SHORT), engine, engine.profile(),
                                                cache), (0.7, 0.1, 0.3)))
        futures = [pool.submit(runner.run, spec, root / name, specimen_cache=cache)
                   for name, spec in RUNS.items()]
        for future in futures:
            future.result()
    return {name: root / name for name in RUNS}


def result(run_dir: Path) -> dict:
    return json.loads((run_dir / "result.json").read_text())


def bonds(run_dir: Path) -> pd.DataFrame:
    """The bonds the deck installed, with their contact type from the particle classes."""
    table = get_engine("yade").read_bonds(run_dir)
    fine = pd.read_csv(run_dir / "particles.csv").set_index("id")["class"] == specimen.FINE
    table["touches_fine"] = fine[table["id1"]].to_numpy() | fine[table["id2"]].to_numpy()
    return table


def effect_record(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())["effects"]


def test_the_base_run_has_nominal_bonds_frictionless_walls_and_moments_in_bonds_only(effect_runs):
    b = bonds(effect_runs["base"])
    assert np.allclose(b["tensile_strength_MPa"], NOMINAL_TENSILE, rtol=1e-12)
    assert np.allclose(b["cohesion_MPa"], NOMINAL_COHESION, rtol=1e-12)
    record = effect_record(effect_runs["base"])
    assert record["wall_friction_deg"]["top"] == [0.0]
    # the default parallel bond carries its bending moment; a contact without a bond resists no rolling
    assert ModelOptions().bond_model == "parallel"
    assert record["moment_contacts"]["bonded"] > 0 and record["moment_contacts"]["unbonded"] == 0


def test_an_h_dependent_effect_at_the_reference_h_reproduces_the_base_run_exactly(effect_runs):
    # binder dilution and density by H are both on, and both neutral at H = 0.3
    for name in ("curve_raw.csv", "bonds_raw.csv", "particles.csv"):
        assert (effect_runs["binder_1_H0.3"] / name).read_bytes() == \
            (effect_runs["base_H0.3"] / name).read_bytes(), name


def test_fine_bond_strength_scales_bonds_touching_fines_and_the_peak(effect_runs):
    b = bonds(effect_runs["fine_bond_0.5"])
    fine, coarse = b[b["touches_fine"]], b[~b["touches_fine"]]
    assert len(fine) > len(coarse) > 0   # H = 0.7: most bonds are types II and III
    assert np.allclose(fine["tensile_strength_MPa"], 0.5 * NOMINAL_TENSILE, rtol=1e-12)
    assert np.allclose(fine["cohesion_MPa"], 0.5 * NOMINAL_COHESION, rtol=1e-12)
    assert np.allclose(coarse["tensile_strength_MPa"], NOMINAL_TENSILE, rtol=1e-12)
    # halving most bond strengths: a far larger drop (about 40% seen) than a run's noise
    assert result(effect_runs["fine_bond_0.5"])["peak_MPa"] < 0.85 * result(effect_runs["base"])["peak_MPa"]


def test_binder_dilution_weakens_bonds_at_high_h_and_strengthens_them_at_low_h(effect_runs):
    for name, h in (("binder_1", 0.7), ("binder_1_H0.1", 0.1)):
        expected = binder_dilution_factor(specimen.profile("tiny").specimen(h), 1.0)
        b = bonds(effect_runs[name])
        assert np.allclose(b["tensile_strength_MPa"], expected * NOMINAL_TENSILE, rtol=1e-12)
        assert np.allclose(b["cohesion_MPa"], expected * NOMINAL_COHESION, rtol=1e-12)
        assert (expected < 0.7) if h == 0.7 else (expected > 1.3)
    # every bond a third weaker at H = 0.7: the peak falls well beyond a run's noise (32% seen)
    assert result(effect_runs["binder_1"])["peak_MPa"] < 0.85 * result(effect_runs["base"])["peak_MPa"]


def test_weibull_bond_strengths_have_the_nominal_mean_the_modulus_spread_and_are_reproducible(
        effect_runs):
    m = 3.0
    b = bonds(effect_runs["weibull_3"])
    factor = b["tensile_strength_MPa"] / NOMINAL_TENSILE
    assert np.allclose(b["cohesion_MPa"] / NOMINAL_COHESION, factor, rtol=1e-12)  # one per bond
    cv = math.sqrt(math.gamma(1 + 2 / m) / math.gamma(1 + 1 / m) ** 2 - 1)   # 0.363
    n = len(factor)
    assert abs(factor.mean() - 1.0) < 4 * cv / math.sqrt(n)
    assert factor.std() / factor.mean() == pytest.approx(cv, rel=0.15)
    scale = 1 / math.gamma(1 + 1 / m)
    assert stats.kstest(factor, stats.weibull_min(m, scale=scale).cdf).pvalue > 1e-3
    # the draw is the documented one: the specimen seed, the bonds in sorted pair order
    rng = random.Random(1)
    pairs = sorted(zip(b["id1"], b["id2"]))
    drawn = {p: scale * (-math.log(1 - rng.random())) ** (1 / m) for p in pairs}
    assert np.allclose(factor, [drawn[p] for p in zip(b["id1"], b["id2"])], rtol=1e-12)
    assert pd.read_csv(effect_runs["weibull_3"] / "bonds_raw.csv")[["id1", "id2"]].equals(
        pd.read_csv(effect_runs["base"] / "bonds_raw.csv")[["id1", "id2"]])


def test_density_by_h_changes_the_porosity_by_the_slope_times_h_minus_0_3(effect_runs):
    base = result(effect_runs["released"])
    for name, change in (("denser", -0.04), ("looser", 0.04)):
        assert result(effect_runs[name])["porosity"] == pytest.approx(base["porosity"] + change,
                                                                        abs=1e-9)
    # a denser mix has more bonds per disc, a looser one fewer, and both start stable: nothing is
    # locked in, hardly a bond breaks (a mould that pre-stressed them would break many at once),
    # and the load at the short run's end is near the released base run's at that strain
    n = {k: result(effect_runs[k])["n_bonds_initial"] for k in ("denser", "released", "looser")}
    assert n["denser"] > n["released"] > n["looser"]
    curve = pd.read_csv(effect_runs["released"] / "curve.csv")
    for name in ("denser", "looser"):
        run = result(effect_runs[name])
        assert abs(run["locked_in_stress_MPa"]) < 1e-9
        at_base = np.interp(run["axial_strain_at_peak"], curve["axial_strain"], curve["deviator_MPa"])
        assert run["n_bonds_broken"] <= 0.01 * run["n_bonds_initial"]
        assert 0.7 < run["peak_MPa"] / at_base < 1.3


def test_a_looser_specimen_keeps_its_bonds_in_tension_and_is_softer(effect_runs):
    """Expanded before bonding, no two discs touch: every bond spans a gap. They must carry the
    grips' pull as the compacted specimen's do (YADE's setCohesionNow, left set by a bonding step
    with no contact, once zeroed all of them at the first loading step and the load stayed 0)."""
    base, looser = result(effect_runs["released_tension"]), result(effect_runs["looser_tension"])
    assert looser["n_bonds_initial"] < base["n_bonds_initial"]
    # fewer bonds per disc: softer and weaker, but of the compacted specimen's order (seen: 6%
    # and 7% below it on this packing)
    for quantity in ("E_MPa", "peak_MPa"):
        assert 0.5 * base[quantity] < looser[quantity] < base[quantity]


def test_fine_stiffness_stiffens_a_fine_rich_specimen(effect_runs):
    # doubling the stiffness of the class that makes most contacts: E rises far beyond noise (36% seen)
    assert result(effect_runs["fine_stiffness_2"])["E_MPa"] > 1.15 * result(effect_runs["base"])["E_MPa"]


def test_rolling_resistance_puts_moments_at_unbonded_contacts_too(effect_runs):
    record = effect_record(effect_runs["rolling_0.3"])
    assert record["moment_contacts"]["bonded"] > 0 and record["moment_contacts"]["unbonded"] > 0
    assert effect_record(effect_runs["base"])["moment_contacts"]["unbonded"] == 0
    # no peak is asserted: with the parallel bond an intact bond already bends by its own moment,
    # and the tiny UCT peak moved by 0.1% (0.963 against 0.962 MPa; 53% with the cohesive bond,
    # whose bonds have no moment of their own)


def test_platen_friction_acts_on_platens_and_lateral_walls_above_the_grain_friction(effect_runs):
    friction = effect_record(effect_runs["platen_40"])["wall_friction_deg"]
    assert set(friction) == {"top", "bottom", "left", "right"}
    assert all(angles == [40.0] for angles in friction.values()), friction
