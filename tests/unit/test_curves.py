import numpy as np
import pytest

from rfca.analysis import curves


def synthetic_curve(E=400.0, peak=1.2, soft_modulus=-2000.0, n=400):
    """Linear to 70% of peak, a parabolic cap to the peak, then a linear drop."""
    strain = np.linspace(0, 0.006, n)
    eps_lin = 0.7 * peak / E
    eps_peak = eps_lin + 2 * 0.3 * peak / E
    load = np.where(strain <= eps_lin, E * strain,
                    peak - 0.3 * peak * ((eps_peak - strain) / (eps_peak - eps_lin)) ** 2)
    load = np.where(strain > eps_peak, peak + soft_modulus * (strain - eps_peak), load)
    return strain, np.maximum(load, 0.1 * peak)


def test_regression_modulus_recovers_the_linear_branch():
    strain, load = synthetic_curve(E=400.0)
    m = curves.elastic_modulus(strain, load, "regression")
    assert m.E_MPa == pytest.approx(400.0, rel=1e-6) and m.R2 > 0.9999


def test_tangent_and_secant_at_half_peak_on_linear_branch():
    strain, load = synthetic_curve(E=350.0)
    assert curves.elastic_modulus(strain, load, "tangent50").E_MPa == pytest.approx(350.0, rel=1e-6)
    assert curves.elastic_modulus(strain, load, "secant50").E_MPa == pytest.approx(350.0, rel=0.02)


def test_unknown_method_is_refused():
    from rfca.errors import InputError
    with pytest.raises(InputError, match="method = 'chord'.*regression, tangent50, secant50"):
        curves.elastic_modulus(np.arange(5.0), np.arange(5.0), "chord")


def test_peak_and_residual():
    strain, load = synthetic_curve(peak=1.2)
    p, s, i = curves.peak(strain, load)
    assert p == pytest.approx(1.2, rel=1e-3) and load[i] == p and strain[i] == s
    assert curves.residual_strength(strain, load) == pytest.approx(0.12, rel=1e-6)


def test_brittleness_separates_a_steep_drop_from_softening():
    strain, brittle = synthetic_curve(E=400.0, soft_modulus=-4000.0, n=6000)
    _, soft = synthetic_curve(E=400.0, soft_modulus=-200.0, n=6000)
    b = curves.brittleness(strain, brittle, 400.0)
    s = curves.brittleness(strain, soft, 400.0)
    assert b == pytest.approx(10.0, rel=0.05) and s == pytest.approx(0.5, rel=0.05)


def test_too_few_points_give_nan_not_a_number():
    m = curves.elastic_modulus(np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    assert np.isnan(m.E_MPa)


def test_a_strain_that_defines_no_line_gives_nan_not_an_error():
    # a gauge that lost its discs reads NaN strains; a gauge that never moves reads one strain
    _, load = synthetic_curve(E=400.0)
    for strain in (np.full(len(load), np.nan), np.zeros(len(load))):
        m = curves.elastic_modulus(strain, load)
        assert np.isnan(m.E_MPa) and np.isnan(m.R2) and m.n_points >= 3


def test_poisson_ratio_recovers_the_lateral_slope_in_compression_and_tension():
    strain, load = synthetic_curve()
    lateral = -0.2 * strain                      # compression positive: the sides expand
    assert curves.poisson_ratio(strain, lateral, load) == pytest.approx(0.2, rel=1e-6)
    # tension, as loading_branch signs it: extension positive, the sides contract
    assert curves.poisson_ratio(strain, -0.25 * strain, load) == pytest.approx(0.25, rel=1e-6)
    assert np.isnan(curves.poisson_ratio(strain[:2], lateral[:2], load[:2]))


def test_the_modulus_comes_from_the_first_rise_not_a_reloading_after_an_early_crack():
    # rises at 400 to 0.9, cracks and drops to 0.6, climbs at 150 to a higher peak of 1.3
    strain = np.concatenate([np.linspace(0, 0.9 / 400, 50), np.linspace(0.00226, 0.0028, 5),
                             0.0028 + np.linspace(0, 0.7 / 150, 60)])
    load = np.concatenate([np.linspace(0, 0.9, 50), np.linspace(0.9, 0.6, 5),
                           0.6 + np.linspace(0, 0.7, 60)])
    m = curves.elastic_modulus(strain, load)
    assert m.E_MPa == pytest.approx(400.0, rel=1e-3) and m.R2 > 0.999
    assert curves.poisson_ratio(strain, -0.2 * strain, load) == pytest.approx(0.2, rel=1e-6)
