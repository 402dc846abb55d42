import ast
from dataclasses import replace

import jinja2
import pytest

from rfca.engines.base import EngineProfile, make_environment, python_literal
from rfca.engines.yade import Yade
from rfca.errors import InputError
from rfca.runspec import LoadingSpec
from tests.golden import GOLDEN, golden_runs, rendered


@pytest.mark.parametrize("name", ["specimen.py", "uct.py", "triaxial.py", "tension.py"])
def test_decks_match_golden_files(name):
    assert rendered()[name] == (GOLDEN / name).read_text(), \
        f"{name} differs from its golden file: review, then run python -m tests.golden"


@pytest.mark.parametrize("name", ["specimen.py", "uct.py", "triaxial.py", "tension.py"])
def test_decks_are_valid_python(name):
    ast.parse(rendered()[name])


def _top_level_statements(text):
    return [type(node).__name__ for node in ast.parse(text).body]


HOSTILE = "x'\n__import__('os').system('touch /tmp/pwned')\n'"


def test_hostile_string_stays_a_literal():
    engine = Yade()
    run = golden_runs()["uct"]
    params = engine.test_params(run)
    clean = engine._render("uct.py.j2", "uct.py", "uct test", params)
    hostile = engine._render("uct.py.j2", "uct.py", HOSTILE,
                             dict(params, packing_csv=HOSTILE))
    # same program shape: the hostile text added no statement, it is one string constant
    assert _top_level_statements(hostile) == _top_level_statements(clean)
    tree = ast.parse(hostile)
    p_dict = next(n.value for n in tree.body
                  if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "P")
    values = {k.value: v for k, v in zip(p_dict.keys, p_dict.values)}
    assert isinstance(values["packing_csv"], ast.Constant)
    assert values["packing_csv"].value == HOSTILE
    assert "__import__" not in "".join(
        line for line in hostile.splitlines() if not line.lstrip().startswith(("#", "'")))


def test_unquoted_value_of_another_type_is_refused():
    env = make_environment("yade", python_literal)
    template = env.from_string("x = {{ value }}")
    assert template.render(value=1.5) == "x = 1.5"
    with pytest.raises(jinja2.TemplateError, match="unquoted"):
        template.render(value="os.system('rm -rf /')")
    with pytest.raises(jinja2.TemplateError, match="non-finite"):
        template.render(value=float("nan"))


def test_numpy_numbers_reach_a_deck_as_python_literals():
    import numpy as np
    template = make_environment("yade", python_literal).from_string("x = {{ value }}")
    assert template.render(value=np.float64(3e5)) == "x = 300000.0"   # not np.float64(300000.0)
    assert template.render(value=[np.int64(7), np.float32(0.5)]) == "x = [7, 0.5]"
    with pytest.raises(jinja2.TemplateError, match="non-finite"):
        template.render(value=np.float64("inf"))


def test_missing_template_value_is_an_error_not_a_blank():
    env = make_environment("yade", python_literal)
    with pytest.raises(jinja2.UndefinedError):
        env.from_string("x = {{ missing }}").render()


@pytest.mark.parametrize("kwargs, field", [
    ({"test": "uct; import os"}, "test"),
    ({"test": "triaxial", "sigma3_MPa": "0.2"}, "sigma3_MPa"),
    ({"test": "triaxial", "sigma3_MPa": -0.1}, "sigma3_MPa"),
    ({"test": "uct", "sigma3_MPa": 0.2}, "sigma3_MPa"),
    ({"test": "uct", "strain_rate_per_s": float("inf")}, "strain_rate_per_s"),
    ({"test": "uct", "fast_rate_until_broken": 0.9}, "fast_rate_until_broken"),
])
def test_loading_values_are_validated_before_any_deck(kwargs, field):
    with pytest.raises(InputError) as err:
        LoadingSpec(**kwargs)
    assert err.value.field == field and "allowed" in str(err.value)


def test_every_spec_value_reaches_the_deck():
    run = golden_runs()["triaxial"]
    params = Yade().test_params(replace(run, loading=replace(run.loading, sigma3_MPa=0.4,
                                                             fast_rate_until_broken=0.02)))
    assert params["sigma3_Pa"] == pytest.approx(4e5)
    assert params["fast_rate_until_broken"] == 0.02
    assert params["bond_tensile_Pa"] == pytest.approx(0.3e6)
    assert params["friction_rad"] == pytest.approx(0.5235987755982988)


def test_the_engine_runs_single_threaded_in_a_private_network_unless_asked():
    profile = EngineProfile("yade", "/usr/bin/yade", "2023.02a")
    default = Yade().argv(profile, "uct.py")
    assert default[:2] == ["unshare", "-rn"]   # no reachable socket
    assert default[default.index("-j") + 1] == "1"   # bit-reproducible
    assert Yade().argv(profile, "specimen.py", threads=2)[default.index("-j") + 1] == "2"
