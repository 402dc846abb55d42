"""The effect library: its contract with diagnose, option validation and the deck parameters."""
import json
import math
import tomllib
from dataclasses import fields, replace

import numpy as np
import pytest

from rfca import campaign, cli, effects, specimen
from rfca.engines.yade import Yade, binder_dilution_factor
from rfca.errors import InputError
from rfca.materials import Material, ModelOptions
from rfca.runspec import LoadingSpec, RunSpec

# The issue's table: every effect with exactly these names and keys, and its off value.
ISSUE_TABLE = {
    "platen_friction": (("platen_friction_deg",), 0.0),
    "rolling_resistance": (("rolling_resistance", "rolling_strength"), False),
    "fine_stiffness": (("fine_stiffness_factor",), 1.0),
    "binder_dilution": (("binder_dilution_exponent",), 0.0),
    "bond_strength_scatter": (("bond_strength_weibull_modulus",), 0.0),
    "fine_bond_strength": (("fine_bond_strength_factor",), 1.0),
    "density_by_H": (("porosity_slope_per_H",), 0.0),
}
CAMPAIGN = """
[campaign]
engine = "yade"
profile = "tiny"
tests = ["uct"]
fine_fractions = [0.1, 0.3, 0.7]
seeds = [1]
"""


def test_the_library_holds_the_issue_table_with_its_names_keys_and_off_values():
    assert set(ISSUE_TABLE) <= set(effects.BY_NAME)
    for name, (keys, off) in ISSUE_TABLE.items():
        e = effects.effect(name)
        assert e.keys == keys
        off_options = e.override(e.off)
        assert off_options[keys[0]] == off   # the switch (rolling) or the knob itself


def base_for(e: effects.Effect) -> ModelOptions:
    """The default options, with the contacts released for an effect that compresses before
    parallel bonding (density by H)."""
    return ModelOptions(contact_release="porosity_slope_per_H" in e.keys)


@pytest.mark.parametrize("e", effects.EFFECTS, ids=lambda e: e.name)
def test_every_effect_is_a_numeric_knob_whose_off_value_is_the_base_model(e):
    base = base_for(e)
    assert e.options(e.off, base) == base
    assert e.value(base) == e.off
    assert set(e.keys) <= {f.name for f in fields(ModelOptions)}
    lo, hi = e.plausible
    a_lo, a_hi = e.allowed
    assert a_lo <= lo < hi <= a_hi
    assert e.scale in ("linear", "log", "inverse") and (e.scale == "linear" or lo > 0)
    assert lo <= e.probe <= hi and e.strength(e.probe) != 0 and e.strength(e.off) == 0
    assert e.tests and set(e.tests) <= {"uct", "triaxial", "tension"}
    assert e.physics.endswith(".") and e.unit is not None
    for value in (lo, 0.5 * (lo + hi), hi):   # the whole plausible range is accepted
        options = e.options(value, base)
        assert e.value(options) == pytest.approx(value)
        if value != e.off:
            assert options != base
        # the diagnosis' coordinate maps back to the value, and grows away from the off value
        assert e.at_strength(e.strength(value)) == pytest.approx(value)


@pytest.mark.parametrize("e", effects.EFFECTS, ids=lambda e: e.name)
def test_an_effect_value_outside_its_range_names_the_key_and_the_range(e):
    with pytest.raises(InputError) as err:
        e.override(e.allowed[1] * 2 + 1)
    assert err.value.field == e.key and f"{e.allowed[1]:g}" in err.value.allowed
    with pytest.raises(InputError, match=e.key):
        e.override("1.5")


def test_rolling_resistance_is_switched_by_its_knob():
    e = effects.effect("rolling_resistance")
    assert e.override(0.0) == {"rolling_resistance": False}
    assert e.override(0.2) == {"rolling_resistance": True, "rolling_strength": 0.2}
    base = ModelOptions(platen_friction_deg=5.0)
    assert e.options(0.2, base) == replace(base, rolling_resistance=True, rolling_strength=0.2)


def test_select_keeps_library_order_and_refuses_unknown_names():
    chosen = effects.select("density_by_H, platen_friction")
    assert [e.name for e in chosen] == ["platen_friction", "density_by_H"]
    assert effects.select(None) == effects.EFFECTS
    with pytest.raises(InputError, match="one of platen_friction, rolling_resistance"):
        effects.select("platen_friction,dilation")
    with pytest.raises(InputError):
        effects.select(" , ")


def test_an_effects_override_is_accepted_by_a_campaign_file():
    override = {"options": effects.effect("fine_bond_strength").override(1.5)}
    assert override == {"options": {"fine_bond_strength_factor": 1.5}}
    camp = campaign.parse({**tomllib.loads(CAMPAIGN), **override})
    assert camp.options == ModelOptions(fine_bond_strength_factor=1.5)


def test_effects_command_prints_the_table_and_json(capsys):
    assert cli.main(["effects", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [d["name"] for d in listed] == [e.name for e in effects.EFFECTS]
    scatter = next(d for d in listed if d["name"] == "bond_strength_scatter")
    assert scatter["keys"] == ["bond_strength_weibull_modulus"] and scatter["off"] == 0
    assert scatter["plausible"] == [2.0, 20.0] and scatter["allowed"] == [1.0, 100.0]
    rolling = next(d for d in listed if d["name"] == "rolling_resistance")
    assert rolling["off_options"] == {"rolling_resistance": False}
    assert cli.main(["effects"]) == 0
    text = capsys.readouterr().out
    for e in effects.EFFECTS:
        assert e.name in text and e.key in text
    assert " ".join(text.split()).count("(S_ref / S(H))^n") == 1   # physics wrapped, not cut


@pytest.mark.parametrize("e", effects.EFFECTS, ids=lambda e: e.name)
def test_every_effect_has_a_physical_range_inside_its_allowed_one_with_a_source(e):
    lo, hi = e.physical
    a_lo, a_hi = e.allowed
    assert a_lo <= lo < hi <= a_hi
    assert len(e.source) > 40 and e.bound in ("cut", "prior")
    assert e.prior_sd is None or 0 < e.prior_sd < hi - lo
    assert e.implausible(e.off) is None   # the base model is never judged
    assert e.implausible(0.5 * (lo + hi)) is None


def test_a_value_outside_the_physical_range_is_implausible_with_value_range_and_source():
    stiff = effects.effect("fine_stiffness")
    assert stiff.bound == "cut" and stiff.physical[1] == 1.0   # fly ash is softer than quartz
    reason = stiff.implausible(1.38)
    assert "1.38" in reason and "0.2 .. 1" in reason and "Rock Physics Handbook" in reason
    assert stiff.implausible(0.7) is None
    dense = effects.effect("density_by_H")   # a prior: its tails reach PRIOR_Z sd beyond
    assert dense.bound == "prior"
    edge = dense.physical[1] + effects.PRIOR_Z * dense.prior_sd
    assert dense.implausible(0.99 * edge) is None
    assert "prior" in dense.implausible(1.01 * edge) and "Table 1" in dense.implausible(0.1)


def test_the_json_listing_and_the_table_carry_the_physical_range_and_its_source(capsys):
    assert cli.main(["effects", "--json"]) == 0
    for d in json.loads(capsys.readouterr().out):
        e = effects.effect(d["name"])
        assert d["physical"] == list(e.physical) and d["source"] == e.source
        assert d["bound"] == e.bound and d["prior_sd"] == e.prior_sd
    assert cli.main(["effects"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for e in effects.EFFECTS:
        assert f"Physical range: {e.source}." in text
    assert "0.2 .. 1 (cut)" in text and "-0.2 .. 0 (prior, sd 0.013)" in text


@pytest.mark.parametrize("key, value, allowed", [
    ("binder_dilution_exponent", -0.5, "[0, 3]"),
    ("binder_dilution_exponent", float("nan"), "[0, 3]"),
    ("bond_strength_weibull_modulus", 0.5, "0 (every bond at the nominal strength) or a number in [1, 100]"),
    ("bond_strength_weibull_modulus", True, "0 (every bond"),
    ("bond_strength_weibull_modulus", 101, "[1, 100]"),
    ("fine_bond_strength_factor", 0.0, "[0.01, 100]"),
    ("porosity_slope_per_H", 0.3, "[-0.2, 0.2] per unit H"),
    ("platen_friction_deg", 90, "[0, 89] deg"),
    ("fine_stiffness_factor", "2", "[0.01, 100]"),
    ("genesis_porosity", 0.01, "0 (the packing as compacted) or a number in [0.03, 0.3]"),
    ("genesis_porosity", 0.35, "[0.03, 0.3]"),
    ("contact_release", 1, "true or false"),
])
def test_options_out_of_range_are_refused_with_the_allowed_range(key, value, allowed):
    with pytest.raises(InputError) as err:
        ModelOptions(**{key: value})
    assert err.value.field == key and allowed in err.value.allowed


def test_a_compression_before_parallel_bonding_is_refused_unless_the_contacts_are_released():
    for key, value in (("genesis_porosity", 0.13), ("porosity_slope_per_H", -0.1)):
        with pytest.raises(InputError) as err:
            ModelOptions(**{key: value})
        assert err.value.field == "contact_release" and key in err.value.allowed
        assert ModelOptions(**{key: value}, contact_release=True).contact_release
        assert getattr(ModelOptions(**{key: value}, bond_model="cohesive"), key) == value
    density = effects.effect("density_by_H")
    with pytest.raises(InputError, match="contact_release"):
        density.options(-0.1)
    released = ModelOptions(contact_release=True)
    assert density.options(-0.1, released) == replace(released, porosity_slope_per_H=-0.1)


def test_contact_release_is_refused_without_the_parallel_bond_whose_contact_it_releases():
    with pytest.raises(InputError) as err:
        ModelOptions(bond_model="cohesive", contact_release=True)
    assert err.value.field == "contact_release" and "bond_model = 'cohesive'" in err.value.allowed
    assert ModelOptions(contact_release=True).contact_release   # the default parallel bond


def test_a_campaign_file_names_the_options_key_it_refuses(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN + "[options]\nbond_strength_weibull_modulus = 0.5\n")
    with pytest.raises(InputError, match=r"options\.bond_strength_weibull_modulus = 0\.5"):
        campaign.load(path)


def test_density_by_h_changes_the_porosity_by_the_slope_times_h_minus_its_reference():
    options = ModelOptions(porosity_slope_per_H=-0.1, contact_release=True)
    assert options.porosity_change(0.3) == 0.0 and ModelOptions().porosity_change(0.7) == 0.0
    assert options.porosity_change(0.7) == pytest.approx(-0.04)
    assert options.porosity_change(0.1) == pytest.approx(0.02)
    spec = specimen.profile("tiny").specimen(0.7)
    params = Yade().test_params(RunSpec(specimen=spec, loading=LoadingSpec(test="uct"),
                                        options=options))
    assert params["porosity_change"] == pytest.approx(-0.04)


def test_perimeter_per_solid_area_is_that_of_the_fill():
    for h in (0.1, 0.3, 0.5, 0.7):
        spec = specimen.profile("quick").specimen(h, seed=2)
        fill = specimen.loose_layers(spec)["r_mm"].to_numpy()
        measured = np.sum(2 * np.pi * fill) / np.sum(np.pi * fill**2)
        assert specimen.perimeter_per_solid_area(spec) == pytest.approx(measured, rel=0.03)
    paper = [specimen.perimeter_per_solid_area(specimen.profile("paper").specimen(h))
             for h in (0.1, 0.3, 0.5, 0.7)]
    assert np.all(np.diff(paper) > 0)   # fines bring surface


def test_binder_dilution_weakens_bonds_above_the_reference_h_and_strengthens_them_below():
    tiny = specimen.profile("tiny")
    s = {h: specimen.perimeter_per_solid_area(tiny.specimen(h)) for h in (0.1, 0.3, 0.7)}
    assert binder_dilution_factor(tiny.specimen(0.3), 1.0) == 1.0
    assert binder_dilution_factor(tiny.specimen(0.7), 0.0) == 1.0
    weaker = binder_dilution_factor(tiny.specimen(0.7), 1.0)
    stronger = binder_dilution_factor(tiny.specimen(0.1), 0.5)
    assert weaker == pytest.approx(s[0.3] / s[0.7]) and weaker < 1
    assert stronger == pytest.approx(math.sqrt(s[0.3] / s[0.1])) and stronger > 1


def test_every_effect_reaches_the_test_deck_and_none_the_packing():
    engine = Yade()
    spec = specimen.profile("tiny").specimen(0.7, seed=3)
    loose = specimen.loose_layers(spec)
    base_packing = engine.specimen_params(spec, Material(), ModelOptions(), loose)
    for e in effects.EFFECTS:
        options = e.options(e.plausible[1], base_for(e))
        run = RunSpec(specimen=spec, loading=LoadingSpec(test="uct"), options=options)
        assert engine.specimen_params(spec, Material(), options, loose) == base_packing, e.name
        base_run = RunSpec(specimen=spec, loading=LoadingSpec(test="uct"), options=base_for(e))
        base_params = engine.test_params(base_run)
        changed = {k for k, v in engine.test_params(run).items() if base_params[k] != v}
        assert changed, e.name
    params = engine.test_params(RunSpec(specimen=spec, loading=LoadingSpec(test="uct"),
                                        options=ModelOptions(bond_strength_weibull_modulus=4.0)))
    assert params["bond_strength_weibull_modulus"] == 4.0 and params["bond_strength_seed"] == 3
