"""The fine-aggregate fraction H on the laboratory's and on the DEM's basis, and the batch recipe.

Two different H (Cui et al. 2025):

* the laboratory's H (Eq. 1, Table 1) is the fines' share of the aggregate's **mass**,
  ``w = m_f / (m_f + m_c)`` (fly ash over fly ash plus quartz sand; gypsum and water not counted);
* the DEM's H (Eq. 2) is the fines' share of the **solid area**: ``A_F = A (1 - n) H`` and
  ``A_C = A (1 - n) (1 - H)``, so ``H = A_F / (A_F + A_C)`` and the porosity n cancels. The
  paper's words ("the area occupied by fine particles to the total area of the numerical
  specimen") would count the pores too, but Eq. 2 does not, and Table 2's particle counts rule
  that reading out: Eq. 2-3 reproduce them at n = 0.072, while fines' area over the whole area
  would need at H = 0.7 more fine discs than Table 2 has in all. rfca's specimens follow Eq. 2.

A plane section of an isotropic mixture shows each phase with its volume fraction (Delesse's
principle), so the DEM's H is the fines' share of the aggregate's solid volume:
``H = (w / rho_f) / (w / rho_f + (1 - w) / rho_c)``. The paper assumes equal grain densities
(section 3.1), which makes H = w; pass ``rho_fine_g_cm3 = rho_coarse_g_cm3`` for that.
The porosity enters only the fines' share of the whole specimen area, ``(1 - n) H``
(:func:`specimen_area_share`).

API (all functions take floats or numpy arrays; bad values raise rfca.errors.InputError):
``mass_to_dem_fraction(w, rho_fine_g_cm3, rho_coarse_g_cm3)``,
``dem_to_mass_fraction(H, rho_fine_g_cm3, rho_coarse_g_cm3)``,
``specimen_area_share(H, porosity)``, ``skeleton_porosity(w, density, ...)`` and
``porosity_slope(w, density, ...)``: what measured mix densities say of the DEM's porosity, and
``batch_recipe(w, ...)``: masses of fly ash, quartz sand, gypsum and water (F : Q : G : W, as
Table 1) for a number of cylindrical specimens.

The DEM's discs are the aggregate's grains and its pores everything else (binder, water, air),
so the porosity a measured density speaks of is the aggregate skeleton's,
``n = 1 - a rho / rho_g``: ``a`` the aggregate's share of the mix's mass (F + Q over
F + Q + G + W), ``rho_g = 1 / (w / rho_f + (1 - w) / rho_c)`` its grain density. A 3D porosity
is not a 2D one (discs pack far denser than spheres), so only its change with H is carried over
to the specimens (``porosity_slope``, the knob of rfca.effects' density_by_H).
"""
from __future__ import annotations

import math

import numpy as np
from scipy import stats

from . import validate
from .errors import InputError

# Defaults and their sources. Measure your own materials' grain densities (ASTM C188 / EN 1097-7
# pycnometer) and use those: these are typical values, not properties of any one batch.
RHO_FLY_ASH_G_CM3 = 2.2    # low-calcium (class F) fly ash; ACI 232.2R gives 1.9-2.8
RHO_QUARTZ_G_CM3 = 2.65    # mineral density of quartz (Deer, Howie & Zussman)
DEM_POROSITY = 0.072       # the paper's numerical specimens: Table 2's counts by Eq. 2-3
MIX_DENSITY_G_CM3 = 2.2    # the paper's section 2: mix compacted in the mould at 2.2 g/cm3
GYPSUM_PER_AGGREGATE = 0.1   # Table 1: G = 50 per F + Q = 500, in every group
WATER_PER_AGGREGATE = 0.1    # Table 1: W = 50 per F + Q = 500
TABLE1_AGGREGATE = 500.0     # Table 1 writes ratios with F + Q = 500


def _fraction(field: str, value, where: str):
    x = np.asarray(value, float)
    if not np.all(np.isfinite(x)) or np.any(x < 0) or np.any(x > 1):
        raise InputError(field, value, "a fraction in [0, 1]", where)
    return x


def _densities(rho_fine: float, rho_coarse: float, where: str) -> tuple[float, float]:
    return (validate.number("rho_fine_g_cm3", rho_fine, 0.5, 10, unit="g/cm3", where=where),
            validate.number("rho_coarse_g_cm3", rho_coarse, 0.5, 10, unit="g/cm3", where=where))


def _same_kind(x: np.ndarray, like):
    return float(x) if np.ndim(like) == 0 else x


def mass_to_dem_fraction(mass_fraction, rho_fine_g_cm3: float = RHO_FLY_ASH_G_CM3,
                         rho_coarse_g_cm3: float = RHO_QUARTZ_G_CM3):
    """The DEM's H (fines' share of the solid area) of a laboratory H (fines' share of the
    aggregate's mass), for the two grain densities."""
    w = _fraction("mass_fraction", mass_fraction, "mass_to_dem_fraction")
    rf, rc = _densities(rho_fine_g_cm3, rho_coarse_g_cm3, "mass_to_dem_fraction")
    return _same_kind((w / rf) / (w / rf + (1.0 - w) / rc), mass_fraction)


def dem_to_mass_fraction(dem_fraction, rho_fine_g_cm3: float = RHO_FLY_ASH_G_CM3,
                         rho_coarse_g_cm3: float = RHO_QUARTZ_G_CM3):
    """The laboratory's H (fines' share of the aggregate's mass) of a DEM H (fines' share of
    the solid area); the inverse of :func:`mass_to_dem_fraction`."""
    h = _fraction("dem_fraction", dem_fraction, "dem_to_mass_fraction")
    rf, rc = _densities(rho_fine_g_cm3, rho_coarse_g_cm3, "dem_to_mass_fraction")
    return _same_kind(h * rf / (h * rf + (1.0 - h) * rc), dem_fraction)


def specimen_area_share(dem_fraction, porosity: float = DEM_POROSITY):
    """Fines' area over the whole specimen area, pores included: A_F / A = (1 - n) H (Eq. 2)."""
    h = _fraction("dem_fraction", dem_fraction, "specimen_area_share")
    n = validate.number("porosity", porosity, 0, 1, hi_open=True, where="specimen_area_share")
    return _same_kind((1.0 - n) * h, dem_fraction)


def skeleton_porosity(mass_fraction, density_g_cm3, aggregate_share: float | None = None,
                      rho_fine_g_cm3: float = RHO_FLY_ASH_G_CM3,
                      rho_coarse_g_cm3: float = RHO_QUARTZ_G_CM3):
    """The porosity of the aggregate skeleton of a mix of measured density, ``1 - a rho /
    rho_g``; ``aggregate_share`` a (default Table 1's: F + Q = 500 of 600) as a number or one per
    mix. A porosity below 0 means the grain densities cannot hold that density: refused."""
    where = "skeleton_porosity"
    w = _fraction("mass_fraction", mass_fraction, where)
    rho = np.asarray(density_g_cm3, float)
    if rho.shape != np.shape(w) or not np.all((rho >= 0.1) & (rho <= 20)):
        raise InputError("density_g_cm3", density_g_cm3, "one density per mix, 0.1 .. 20 g/cm3",
                         where)
    a = np.asarray(1.0 / (1.0 + GYPSUM_PER_AGGREGATE + WATER_PER_AGGREGATE)
                   if aggregate_share is None else aggregate_share, float)
    if not np.all((a > 0) & (a <= 1)):
        raise InputError("aggregate_share", aggregate_share, "(0, 1]: F + Q over the mix", where)
    rf, rc = _densities(rho_fine_g_cm3, rho_coarse_g_cm3, where)
    n = 1.0 - a * rho * (w / rf + (1.0 - w) / rc)
    if np.any(n < 0):
        raise InputError("density_g_cm3", density_g_cm3, f"densities that grains of {rf:g} "
                         f"(fines) and {rc:g} g/cm3 (coarse) can reach: a porosity of "
                         f"{float(np.min(n)):.3g} follows; check the grain densities", where)
    return _same_kind(n, mass_fraction)


def porosity_slope(mass_fraction, density_g_cm3, aggregate_share: float | None = None,
                   rho_fine_g_cm3: float = RHO_FLY_ASH_G_CM3,
                   rho_coarse_g_cm3: float = RHO_QUARTZ_G_CM3) -> tuple[float, float]:
    """d n / d H of the skeleton porosity (:func:`skeleton_porosity`) against the DEM's H, by
    least squares over 3 or more mixes: (slope, its standard error)."""
    w = np.atleast_1d(np.asarray(mass_fraction, float))
    if len(w) < 3 or len(set(w.tolist())) < 2:
        raise InputError("density_g_cm3", f"{len(w)} mixes", "3 or more mixes at 2 or more H "
                         "for a porosity slope", "porosity_slope")
    n = skeleton_porosity(w, np.atleast_1d(np.asarray(density_g_cm3, float)), aggregate_share,
                          rho_fine_g_cm3, rho_coarse_g_cm3)
    fit = stats.linregress(mass_to_dem_fraction(w, rho_fine_g_cm3, rho_coarse_g_cm3), n)
    return float(fit.slope), float(fit.stderr)


def batch_recipe(mass_fraction: float, *, n_specimens: int = 3, diameter_mm: float = 50.0,
                 height_mm: float = 100.0, density_g_cm3: float = MIX_DENSITY_G_CM3,
                 gypsum_per_aggregate: float = GYPSUM_PER_AGGREGATE,
                 water_per_aggregate: float = WATER_PER_AGGREGATE,
                 allowance: float = 0.1) -> dict:
    """Masses in g of fly ash (F), quartz sand (Q), gypsum (G) and water (W) for ``n_specimens``
    cylinders of the given size compacted to ``density_g_cm3`` (the mix as placed in the mould),
    plus ``allowance`` (a share, 0.1 = 10%) for what is lost in mixing and handling.

    ``mass_fraction`` is the laboratory's H; gypsum and water are given per mass of aggregate
    (Table 1: 50 each per 500 of F + Q). ``ratio_F_Q_G_W`` is written as Table 1 writes it."""
    where = "batch_recipe"
    w = float(_fraction("mass_fraction", mass_fraction, where))
    n = validate.number("n_specimens", n_specimens, 1, 1000, integer=True, where=where)
    d = validate.number("diameter_mm", diameter_mm, 1, 2000, lo_open=True, unit="mm", where=where)
    h = validate.number("height_mm", height_mm, 1, 4000, lo_open=True, unit="mm", where=where)
    rho = validate.number("density_g_cm3", density_g_cm3, 0.5, 10, unit="g/cm3", where=where)
    g = validate.number("gypsum_per_aggregate", gypsum_per_aggregate, 0, 10, where=where)
    wat = validate.number("water_per_aggregate", water_per_aggregate, 0, 10, where=where)
    extra = validate.number("allowance", allowance, 0, 1, where=where)
    volume_cm3 = math.pi * (d / 20.0) ** 2 * (h / 10.0)
    per_specimen = rho * volume_cm3
    total = n * per_specimen * (1.0 + extra)
    aggregate = total / (1.0 + g + wat)
    masses = {"fly_ash_g": w * aggregate, "quartz_sand_g": (1.0 - w) * aggregate,
              "gypsum_g": g * aggregate, "water_g": wat * aggregate}
    ratio = [TABLE1_AGGREGATE * r for r in (w, 1.0 - w, g, wat)]
    return {"mass_fraction_H": w, "ratio_F_Q_G_W": ratio, "masses_g": masses,
            "total_g": total, "n_specimens": n, "diameter_mm": d, "height_mm": h,
            "specimen_volume_cm3": volume_cm3, "mass_per_specimen_g": per_specimen,
            "density_g_cm3": rho, "allowance": extra,
            "gypsum_per_aggregate": g, "water_per_aggregate": wat}
