"""Mix design from a prototype rock (Cui et al. 2025, section 5, Fig. 15).

Prototype properties -> model targets by the similarity rule -> for each target the range of the
DEM's H where its relation, with the relation's uncertainty, meets the target within tolerance ->
the intersection, a verdict per target, the chosen H, and the batch recipe by mass.

The relations come from a fits.json (``rfca fit``, a campaign, or the paper's relations in
campaigns/data/relations_cui2025.json); the unit weight from measured densities of the mix
(campaigns/data/lab_uct_cui2025.csv: Table 1), because a 2D DEM without binder and water does
not predict it. The DEM's H and the laboratory's H are converted by rfca.mixture.
"""
from __future__ import annotations

import json
import math
import tomllib
import zlib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import optimize, stats

from . import measured, mixture, validate
from .analysis import relations
from .analysis.study import MIN_R2, as_json
from .errors import InputError, UntrustedFit

G_KN_PER_KG = 9.80665e-3           # unit weight (kN/m3) = density (kg/m3) * g
REPO_DATA = Path(__file__).resolve().parent.parent / "campaigns" / "data"
DEFAULT_DENSITY_TABLE = REPO_DATA / "lab_uct_cui2025.csv"
PAPER_FITS = REPO_DATA / "relations_cui2025.json"   # the paper's relations as a fits.json
FITTED = ("E_MPa", "c_MPa", "phi_deg")   # the relations a fits.json must hold
LABELS = {"E_MPa": ("elastic modulus E", "MPa"), "c_MPa": ("cohesion c", "MPa"),
          "phi_deg": ("friction angle phi", "deg"), "ucs_MPa": ("uniaxial strength", "MPa"),
          "unit_weight_kN_m3": ("unit weight", "kN/m3")}
GRID_POINTS = 601   # H step 0.001 on [0.1, 0.7]; piece ends are refined by root finding

relations.register(relations.Form(
    "linear_density_g_cm3", "density_g_cm3", ("fine_fraction",), ("slope", "intercept"),
    lambda X, a, b: a * X[0] + b, lambda X, y: [0.0, float(np.mean(y))],
    "density = slope H_lab + intercept (measured mix densities)"))


@dataclass(frozen=True)
class Prototype:
    """The prototype rock: MPa, degrees, kN/m3."""
    E_MPa: float
    c_MPa: float
    phi_deg: float
    unit_weight_kN_m3: float
    ucs_MPa: float | None = None
    poisson_ratio: float | None = None

    def check(self, where: str) -> None:
        for name in ("E_MPa", "c_MPa", "unit_weight_kN_m3"):
            validate.number(f"prototype.{name}", getattr(self, name), 0, None, lo_open=True,
                            unit=LABELS[name][1], where=where)
        validate.number("prototype.phi_deg", self.phi_deg, 0, 90, lo_open=True, hi_open=True,
                        unit="deg", where=where)
        if self.ucs_MPa is not None:
            validate.number("prototype.ucs_MPa", self.ucs_MPa, 0, None, lo_open=True, unit="MPa",
                            where=where)
        if self.poisson_ratio is not None:
            validate.number("prototype.poisson_ratio", self.poisson_ratio, 0, 0.5, hi_open=True,
                            where=where)


@dataclass(frozen=True)
class DesignInput:
    """Everything a design is made from; design.json records it, so a design can be redone."""
    prototype: Prototype
    geometric_scale: float                 # C_L = L_prototype / L_model
    unit_weight_scale: float = 1.0         # C_gamma; the stress scale is C_sigma = C_L C_gamma
    fits: str = str(PAPER_FITS)
    tolerance: dict[str, float] = field(default_factory=dict)   # relative, per target
    default_tolerance: float = 0.1
    sigma3_MPa: float = 0.0                # confinement E is read at (model scale)
    H_range: tuple[float, float] | None = None   # DEM H searched; default: the fitted range
    confidence: float = 0.95
    density_table: str = str(DEFAULT_DENSITY_TABLE)
    rho_fine_g_cm3: float = mixture.RHO_FLY_ASH_G_CM3
    rho_coarse_g_cm3: float = mixture.RHO_QUARTZ_G_CM3
    dem_porosity: float = mixture.DEM_POROSITY
    n_specimens: int = 3
    diameter_mm: float = 50.0
    height_mm: float = 100.0
    mix_density_g_cm3: float = mixture.MIX_DENSITY_G_CM3
    gypsum_per_aggregate: float = mixture.GYPSUM_PER_AGGREGATE
    water_per_aggregate: float = mixture.WATER_PER_AGGREGATE
    allowance: float = 0.1

    def check(self, where: str = "design") -> None:
        self.prototype.check(where)
        validate.number("geometric_scale", self.geometric_scale, 0, None, lo_open=True, where=where)
        validate.number("unit_weight_scale", self.unit_weight_scale, 0, None, lo_open=True,
                        where=where)
        validate.number("tolerance", self.default_tolerance, 0, 1, lo_open=True, hi_open=True,
                        where=where)
        for name, tol in self.tolerance.items():
            validate.choice("tolerance key", name, LABELS, where)
            validate.number(f"tolerance.{name}", tol, 0, 1, lo_open=True, hi_open=True, where=where)
        validate.number("sigma3_MPa", self.sigma3_MPa, 0, None, unit="MPa", where=where)
        validate.number("confidence", self.confidence, 0.5, 1, hi_open=True, where=where)
        if self.H_range is not None:
            if len(self.H_range) != 2:
                raise InputError("H_range", self.H_range, "two numbers [H_lo, H_hi]", where)
            lo, hi = (validate.number("H_range", v, 0, 1, lo_open=True, hi_open=True, where=where)
                      for v in self.H_range)
            if lo >= hi:
                raise InputError("H_range", list(self.H_range), "H_lo < H_hi", where)
        validate.number("dem_porosity", self.dem_porosity, 0, 1, hi_open=True, where=where)
        # the recipe and the conversion validate their own inputs; fail here, before any work
        mixture.batch_recipe(0.5, **self._recipe_options())
        mixture.mass_to_dem_fraction(0.5, self.rho_fine_g_cm3, self.rho_coarse_g_cm3)

    def _recipe_options(self) -> dict:
        return dict(n_specimens=self.n_specimens, diameter_mm=self.diameter_mm,
                    height_mm=self.height_mm, density_g_cm3=self.mix_density_g_cm3,
                    gypsum_per_aggregate=self.gypsum_per_aggregate,
                    water_per_aggregate=self.water_per_aggregate, allowance=self.allowance)

    def tolerance_for(self, name: str) -> float:
        return self.tolerance.get(name, self.default_tolerance)


def similarity_targets(proto: Prototype, geometric_scale: float,
                       unit_weight_scale: float) -> dict[str, float]:
    """The paper's rule (section 5, step 2): E, c (and the UCS) divided by the stress scale
    C_sigma = C_L C_gamma; phi and Poisson's ratio equal; the unit weight divided by C_gamma."""
    c_sigma = geometric_scale * unit_weight_scale
    targets = {"E_MPa": proto.E_MPa / c_sigma, "c_MPa": proto.c_MPa / c_sigma,
               "phi_deg": proto.phi_deg, "unit_weight_kN_m3": proto.unit_weight_kN_m3 / unit_weight_scale}
    if proto.ucs_MPa is not None:
        targets["ucs_MPa"] = proto.ucs_MPa / c_sigma
    if proto.poisson_ratio is not None:
        targets["poisson_ratio"] = proto.poisson_ratio
    return targets


N_DRAWS = 4000   # parameter sets sampled per relation; the sd's own sampling error is ~1%


@dataclass
class Prediction:
    """A property as a function of the DEM's H: the relation's central value and, when its
    uncertainty is known, the same relation over parameter sets drawn from the fit's
    distribution (one row per draw, the same draws at every H so the band is smooth in H);
    the H range it was fitted over; the degrees of freedom of the band (None: normal)."""
    name: str
    H_range: tuple[float, float]
    central: Callable[[np.ndarray], np.ndarray]
    samples: Callable[[np.ndarray], np.ndarray] | None
    dof: int | None
    source: dict

    _cache: dict = field(default_factory=dict, repr=False)

    def mean_sd(self, h) -> tuple[np.ndarray, np.ndarray]:
        h = np.atleast_1d(np.asarray(h, float))
        key = h.tobytes()
        if key not in self._cache:   # the same H grid is asked for by every margin
            mean = self.central(h)
            sd = (np.zeros_like(mean) if self.samples is None
                  else np.std(self.samples(h), axis=0, ddof=1))
            if len(self._cache) > 16:
                self._cache.clear()
            self._cache[key] = (mean, sd)
        return self._cache[key]

    def band_factor(self, confidence: float) -> float:
        q = 0.5 + confidence / 2.0
        return float(stats.t.ppf(q, self.dof) if self.dof else stats.norm.ppf(q))


def parameter_draws(name: str, params: np.ndarray, cov: np.ndarray, n: int = N_DRAWS
                    ) -> np.ndarray:
    """``n`` parameter sets from the normal distribution the fit's covariance describes, as
    columns of shape (n, 1) ready to broadcast against an H vector; seeded by the relation's
    name, so a design is reproducible and separate relations draw independently."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    draws = rng.multivariate_normal(params, cov, size=n, method="eigh")
    return [draws[:, [j]] for j in range(params.size)]


def _relation_prediction(name: str, rel: dict, where: str, sigma3_MPa: float,
                         H_range: tuple[float, float], to_variable=lambda h: h,
                         scale: float = 1.0, source: dict | None = None,
                         bootstrap: dict | None = None) -> Prediction:
    """A fitted relation of fits.json as a Prediction over the DEM's H. Its uncertainty is
    propagated by evaluating the relation over parameter sets: the seed bootstrap's refits
    where fits.json holds them (``bootstrap``), else sets drawn with the fit's covariance
    (first-order propagation underestimates Eq. 4's band where exp(H / a2) is curved)."""
    form = relations.FORMS.get(rel.get("form"))
    if form is None:
        raise InputError(f"relations.{name}.form", rel.get("form"),
                         "one of the registered forms " + ", ".join(relations.FORMS), where)
    missing = [p for p in form.params if p not in rel.get("params", {})]
    if missing:
        raise InputError(f"relations.{name}.params", sorted(rel.get("params", {})),
                         f"the parameters {', '.join(form.params)} of {form.name}", where)
    params = np.array([rel["params"][p] for p in form.params], float)

    def evaluate(h: np.ndarray, p) -> np.ndarray:
        x = to_variable(h)
        X = (x,) if len(form.variables) == 1 else (x, np.full_like(x, sigma3_MPa))
        return scale * form.func(X, *p)

    n = rel.get("n_points")
    boot = np.asarray((bootstrap or {}).get("params_draws", []), float)
    if boot.ndim == 2 and boot.shape[0] >= 2 and boot.shape[1] == len(form.params):
        # the specimens as replicates: each seed resample's refit, not a normal approximation
        # (Eq. 4's a2 sits in an exponent, where the fit's covariance draws run wild)
        draws = [boot[:, [j]] for j in range(boot.shape[1])]
        uncertainty = f"the seed bootstrap's {boot.shape[0]} refits propagated"
        dof = None
    else:
        cov, uncertainty = _covariance(rel, form, name, where)
        draws = parameter_draws(name, params, cov) if cov is not None else None
        # residual degrees of freedom of the band; a file may state them (a parameter held fixed)
        dof = rel.get("dof") or (int(n) - len(form.params) if n and int(n) > len(form.params)
                                 else None)
    info = {"form": form.name, "equation": form.equation, "params": rel["params"],
            "R2": rel.get("R2"), "n_points": n, "uncertainty": uncertainty,
            "fitted_H_range": list(H_range), **(source or {})}
    return Prediction(name, H_range, lambda h: evaluate(h, params),
                      None if draws is None else lambda h: evaluate(h, draws), dof, info)


def _covariance(rel: dict, form: relations.Form, name: str, where: str):
    k = len(form.params)
    cov = rel.get("params_cov")
    if cov is not None:
        cov = np.asarray(cov, float)
        if cov.shape != (k, k) or not np.all(np.isfinite(cov)):
            raise InputError(f"relations.{name}.params_cov", "a matrix of another shape or with "
                             "NaN", f"a finite {k} x {k} matrix in the order {form.params}", where)
        return cov, "parameter covariance propagated (sampled)"
    se = rel.get("params_se")
    if se:
        return (np.diag([float(se[p]) ** 2 for p in form.params]),
                "parameter standard errors propagated as uncorrelated (the file has no "
                "covariance; rerun rfca fit to record it)")
    return None, rel.get("uncertainty_note", "none stated by the source: the central relation only")


def _fitted_range(rel: dict, fits: dict, variable: str) -> list[float] | None:
    if variable in rel.get("ranges", {}):
        return [float(v) for v in rel["ranges"][variable]]
    if variable == "fine_fraction":   # fits.json written before relations recorded their ranges
        hs = [r["fine_fraction"] for r in fits.get("mohr_coulomb", [])]
        return [min(hs), max(hs)] if hs else None
    return None


def load_fits(path: Path) -> tuple[dict, Path]:
    """fits.json from a file or a directory holding one (rfca fit, a campaign)."""
    path = Path(path)
    file = path / "fits.json" if path.is_dir() else path
    try:
        fits = json.loads(file.read_text())
    except FileNotFoundError:
        raise InputError("fits", str(path), "a fits.json file or a directory holding one "
                         "(rfca fit, rfca campaign)") from None
    except json.JSONDecodeError as exc:
        raise InputError("fits", str(file), f"a JSON file ({exc})") from None
    if not isinstance(fits, dict) or not isinstance(fits.get("relations"), dict):
        raise InputError("fits", str(file), "a fits.json with a 'relations' object (E_MPa, c_MPa, "
                         "phi_deg), as rfca fit writes")
    missing = [q for q in FITTED if q not in fits["relations"]]
    if missing:
        raise InputError("fits.relations", sorted(fits["relations"]),
                         f"relations for {', '.join(FITTED)} (missing: {', '.join(missing)})",
                         str(file))
    return fits, file


def _per_h_prediction(name: str, points: list[tuple[float, float, float]], dof: int | None,
                      why: str, uncertainty: str) -> Prediction:
    """A quantity measured at each H, as (H, value, standard error) points, linearly interpolated
    between them; its draws are the points drawn independently from their normal errors (seeded
    by the name) and interpolated the same way."""
    hs, values, ses = (np.array(v, float) for v in zip(*sorted(points)))
    draws = (np.random.default_rng(zlib.crc32(name.encode())).standard_normal((N_DRAWS, hs.size))
             * ses + values)

    def samples(h: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(h, hs, d) for d in draws])

    info = {"form": "per-H measurements, linearly interpolated between the H measured",
            "why": why, "points": [[float(h), float(v), float(e)] for h, v, e in zip(hs, values, ses)],
            "uncertainty": uncertainty, "fitted_H_range": [float(hs[0]), float(hs[-1])]}
    return Prediction(name, (float(hs[0]), float(hs[-1])), lambda h: np.interp(h, hs, values),
                      samples, dof, info)


def measured_per_h(fits: dict, name: str, sigma3_MPa: float, why: str
                   ) -> tuple[Prediction | None, str]:
    """Where rfca fit withheld a relation: the quantity at the H it was measured at, with its
    uncertainty over the seeds, or None and the reason there is none. c and phi come from the
    per-H Mohr-Coulomb fits (each standard error the fit's, or its seed-bootstrap 95% interval
    over +-1.96 where fits.json has one and it is larger); E from the seeds' mean at each H at
    the design's sigma3, a level the campaign measured."""
    if name == "E_MPa":
        if "E_per_condition" not in fits:
            return None, f"{why}; fits.json holds no E per condition (rerun rfca fit to record it)"
        rows = [r for r in fits["E_per_condition"]
                if math.isclose(r["sigma3_MPa"], sigma3_MPa, abs_tol=1e-9)]
        if not rows:
            levels = sorted({r["sigma3_MPa"] for r in fits["E_per_condition"]})
            return None, (f"{why}; no E measured at sigma3 = {sigma3_MPa:g} MPa to design from "
                          f"(measured at {', '.join(f'{v:g}' for v in levels)} MPa)")
        if any(r["E_MPa_se"] is None or math.isnan(r["E_MPa_se"]) for r in rows):
            return None, f"{why}; one run per H at sigma3 = {sigma3_MPa:g} MPa gives E no uncertainty"
        points = [(r["fine_fraction"], r["E_MPa"], r["E_MPa_se"]) for r in rows]
        dof = min(r.get("n_specimens", r["n_runs"]) for r in rows) - 1
        uncertainty = "standard error of the mean over the specimens (seeds) at each H"
    else:
        intervals = {r["fine_fraction"]: r.get(f"{name}_ci95") for r in
                     fits.get("seed_bootstrap", {}).get("mohr_coulomb", [])}
        rows = [r for r in fits.get("mohr_coulomb", []) if "error" not in r]
        boot = bool(rows) and all(intervals.get(r["fine_fraction"]) for r in rows)

        def se(r: dict) -> float:
            fitted = r.get(f"{name}_se", math.nan)
            if not boot:
                return fitted
            lo, hi = intervals[r["fine_fraction"]]
            # the larger: a bootstrap over 3 seeds has 10 distinct resamples and can run narrow
            return max(fitted, (hi - lo) / (2 * 1.959964))

        points = [(r["fine_fraction"], r[name], se(r)) for r in rows]
        n = min((r.get("n_points", 0) for r in rows), default=0)
        dof = None if n <= 2 else n - 2
        uncertainty = ("the larger of the per-H Mohr-Coulomb fit's standard error and its seed "
                       "bootstrap's 95% interval over +-1.96" if boot
                       else "the per-H Mohr-Coulomb fits' standard errors")
    if len(points) < 2 or not all(math.isfinite(e) and e >= 0 for _, _, e in points):
        return None, f"{why}; fewer than 2 H measured with an uncertainty to design from"
    return _per_h_prediction(name, points, dof, why, uncertainty), ""


def fitted_predictions(fits: dict, where: str, sigma3_MPa: float
                       ) -> tuple[dict[str, Prediction], dict[str, str]]:
    """Predictions of E, c and phi from fits.json, and the reasons for those it cannot give. A
    relation rfca fit withheld (an untrusted fit has no coefficients to design with) is replaced
    by the quantity measured at each H (measured_per_h), which says so."""
    preds, withheld = {}, {}
    for name in FITTED:
        rel = fits["relations"][name]
        if "error" in rel:
            pred, reason = measured_per_h(fits, name, sigma3_MPa,
                                          f"the relation was withheld by rfca fit ({rel['error']})")
            if pred is None:
                withheld[name] = reason
            else:
                preds[name] = pred
            continue
        h_range = _fitted_range(rel, fits, "fine_fraction")
        if h_range is None:
            raise InputError(f"relations.{name}.ranges", None, "the H range the relation was "
                             "fitted over (ranges.fine_fraction)", where)
        form = relations.FORMS.get(rel.get("form"))
        if form is not None and "sigma3_MPa" in form.variables:
            s3 = _fitted_range(rel, fits, "sigma3_MPa")
            if s3 is not None and not s3[0] - 1e-12 <= sigma3_MPa <= s3[1] + 1e-12:
                raise InputError("sigma3_MPa", sigma3_MPa, f"a confining stress inside the range "
                                 f"E was fitted over, [{s3[0]:g}, {s3[1]:g}] MPa", where)
        preds[name] = _relation_prediction(
            name, rel, where, sigma3_MPa, tuple(h_range),
            bootstrap=fits.get("seed_bootstrap", {}).get("relations", {}).get(name))
    return preds, withheld


def ucs_prediction(c: Prediction, phi: Prediction) -> Prediction:
    """UCS = 2 c cos(phi) / (1 - sin(phi)) (the paper's Eq. 6) from the c and phi relations; their
    draws are paired one to one, which treats the two fits as independent (they are)."""
    def ucs(c_mpa, phi_deg):
        return 2.0 * c_mpa * np.tan(np.radians(45.0 + phi_deg / 2.0))

    samples = None
    if c.samples is not None or phi.samples is not None:
        def samples(h):
            return ucs(c.samples(h) if c.samples else c.central(h),
                       phi.samples(h) if phi.samples else phi.central(h))
    lo, hi = max(c.H_range[0], phi.H_range[0]), min(c.H_range[1], phi.H_range[1])
    dofs = [d for d in (c.dof, phi.dof) if d]
    return Prediction("ucs_MPa", (lo, hi), lambda h: ucs(c.central(h), phi.central(h)), samples,
                      min(dofs) if dofs else None,
                      {"form": "2 c cos(phi) / (1 - sin(phi)) of the c and phi relations (Eq. 6)",
                       "uncertainty": "the c and phi draws combined (independent fits)"})


def unit_weight_prediction(table: Path, design: DesignInput) -> tuple[Prediction | None, str]:
    """Unit weight over the DEM's H from measured densities of the mix against the laboratory's
    H (a linear fit), converted to the DEM's H with the grain densities."""
    where = str(table)
    df = measured.read(table).mix   # the one reader of measured data
    if df is None or "density_g_cm3" not in df:
        raise InputError("density_table", where, "a laboratory table (rfca.measured) with a "
                         "density_g_cm3 column")
    df = df.dropna(subset=["H", "density_g_cm3"])
    try:
        rel = relations.fit("linear_density_g_cm3", (df["H"].to_numpy(float),),
                            df["density_g_cm3"].to_numpy(float))
    except UntrustedFit as exc:
        return None, f"no density relation: {exc}"
    if not (math.isfinite(rel.R2) and rel.R2 >= MIN_R2):
        return None, f"the density relation is untrusted (R2 = {rel.R2:.3f} < {MIN_R2})"
    lab_lo, lab_hi = rel.ranges["fine_fraction"]
    conv = (design.rho_fine_g_cm3, design.rho_coarse_g_cm3)
    h_range = (mixture.mass_to_dem_fraction(lab_lo, *conv), mixture.mass_to_dem_fraction(lab_hi, *conv))
    pred = _relation_prediction(
        "unit_weight_kN_m3", rel.to_dict(), where, 0.0, h_range,
        to_variable=lambda h: mixture.dem_to_mass_fraction(np.clip(h, 0, 1), *conv),
        scale=1000.0 * G_KN_PER_KG,
        source={"table": _shown(where), "fitted_lab_H_range": [lab_lo, lab_hi],
                "note": "density of the mix against the laboratory's H, times g"})
    return pred, ""


def _pieces(margin: Callable[[np.ndarray], np.ndarray], lo: float, hi: float) -> list[list[float]]:
    """The parts of [lo, hi] where margin(H) >= 0, their ends refined by root finding."""
    grid = np.linspace(lo, hi, GRID_POINTS)
    ok = margin(grid) >= 0
    pieces, start = [], None
    scalar = lambda x: float(margin(np.array([x]))[0])   # noqa: E731
    for i, inside in enumerate(ok):
        if inside and start is None:
            start = grid[i] if i == 0 else optimize.brentq(scalar, grid[i - 1], grid[i])
        if start is not None and (not inside or i == len(ok) - 1):
            end = grid[i] if inside else optimize.brentq(scalar, grid[i - 1], grid[i])
            pieces.append([float(start), float(end)])
            start = None
    return pieces


def _intersect(a: list[list[float]], b: list[list[float]]) -> list[list[float]]:
    out = []
    for lo1, hi1 in a:
        for lo2, hi2 in b:
            lo, hi = max(lo1, lo2), min(hi1, hi2)
            if lo <= hi:
                out.append([lo, hi])
    return out


@dataclass
class TargetWindow:
    """One target against its prediction: the margins (>= 0 where met) and their H pieces."""
    name: str
    target: float
    tolerance: float
    prediction: Prediction
    k: float                      # half-width of the confidence band in standard deviations

    def margin(self, level: str) -> Callable[[np.ndarray], np.ndarray]:
        lo, hi = self.target * (1 - self.tolerance), self.target * (1 + self.tolerance)
        sign = {"assured": -1.0, "central": 0.0, "plausible": 1.0}[level]

        def g(h):
            m, s = self.prediction.mean_sd(h)
            return np.minimum(m + sign * self.k * s - lo, hi - m + sign * self.k * s)
        return g

    def pieces(self, level: str, H_range: tuple[float, float]) -> list[list[float]]:
        lo = max(H_range[0], self.prediction.H_range[0])
        hi = min(H_range[1], self.prediction.H_range[1])
        return _pieces(self.margin(level), lo, hi) if lo < hi else []

    def relative_margin(self, h: np.ndarray) -> np.ndarray:
        """The assured margin in units of the tolerance band's half-width (< 0: not met)."""
        return self.margin("assured")(h) / (self.tolerance * self.target)


def _verdict(win: TargetWindow, assured, plausible, H_range) -> tuple[str, str]:
    lo, hi = max(H_range[0], win.prediction.H_range[0]), min(H_range[1], win.prediction.H_range[1])
    if not assured:
        if plausible:
            return "uncertain", ("the relation comes within tolerance, but its "
                                 f"{win.k:.2f}-sigma band is wider than the tolerance allows")
        return "unreachable", "the relation and its band stay outside the tolerance"
    step = (hi - lo) / (GRID_POINTS - 1)
    at_limit = all(min(abs(a - lo), abs(b - hi)) <= step for a, b in assured)
    whole = len(assured) == 1 and assured[0][0] <= lo + step and assured[0][1] >= hi - step

    def crosses(a, b):
        d = win.prediction.mean_sd(np.linspace(a, b, 101))[0] - win.target
        return d.min() <= 0 <= d.max()
    if at_limit and not whole and not any(crosses(a, b) for a, b in assured):
        return "edge", ("met only at a limit of the studied H range; the best match lies "
                        "beyond it, where the relation was not fitted")
    return "met", "met within tolerance, uncertainty included"


SUGGESTIONS = {
    ("E_MPa", "high"): "lower the gypsum (binder) share: binder content raises the modulus and "
                       "strength of these mixes (the paper's section 1, refs. 12, 14)",
    ("E_MPa", "low"): "raise the gypsum (binder) share, which raises modulus and strength "
                      "(the paper's section 1, refs. 12, 14)",
    ("phi_deg", "high"): "the binder barely moves phi (its type, the paper's ref. 13): change "
                         "the aggregates (rounder or finer coarse sand) rather than the binder",
    ("phi_deg", "low"): "the binder barely moves phi (its type, the paper's ref. 13): change "
                        "the aggregates (more angular or coarser sand) rather than the binder",
    ("unit_weight_kN_m3", "high"): "replace part of the fines by a lighter powder, or compact "
                                   "the mix less",
    ("unit_weight_kN_m3", "low"): "add a heavy fine aggregate (barite powder: the paper's "
                                  "section 5 and ref. 11) or compact the mix more",
}
for _q in ("c_MPa", "ucs_MPa"):
    SUGGESTIONS[(_q, "high")], SUGGESTIONS[(_q, "low")] = (SUGGESTIONS[("E_MPa", "high")],
                                                           SUGGESTIONS[("E_MPa", "low")])


def _binding(windows: dict[str, TargetWindow], verdicts: dict[str, str],
             h: np.ndarray) -> tuple[dict, float]:
    """When no H meets every target: the compromise H (where the largest shortfall, relative to
    each target's tolerance, is smallest), the target that misses most there and which way."""
    margins = {n: w.relative_margin(h) for n, w in windows.items()}
    worst = np.min(np.vstack(list(margins.values())), axis=0)
    i = int(np.argmax(worst))
    at = float(h[i])
    name = min(margins, key=lambda n: margins[n][i])
    win = windows[name]
    mean = float(win.prediction.mean_sd(np.array([at]))[0][0])
    direction = "high" if mean > win.target else "low"
    text = (f"{name} is {'above' if direction == 'high' else 'below'} its target at H = {at:.3f} "
            f"({mean:.4g} against {win.target:.4g} {LABELS[name][1]})")
    suggestion = SUGGESTIONS[(name, direction)]
    lo, hi = win.prediction.H_range
    best = h[int(np.argmax(margins[name]))]
    if verdicts[name] in ("edge", "unreachable") and min(best - lo, hi - best) <= (hi - lo) / 50:
        suggestion += (f"; its relation comes closest at H = {best:.2f}, the limit of the "
                       "studied range: runs beyond it would show whether H alone can get there")
    if name in ("c_MPa", "ucs_MPa") and verdicts.get("E_MPa") in ("met", "edge"):
        ratio = win.target / windows["E_MPa"].target
        mix = (win.prediction.mean_sd(h)[0] / windows["E_MPa"].prediction.mean_sd(h)[0])
        text += (f"; no similarity scale fixes this, since E and {name} are both divided by "
                 f"C_sigma: the prototype's {name} / E is {ratio:.2g}, the mix's "
                 f"{mix.min():.2g}-{mix.max():.2g}")
        suggestion += (f"; {name} has to change relative to E: the binder's type also moves "
                       "strength and modulus (the paper's ref. 13), by amounts only proportioning "
                       "tests can tell")
    if verdicts[name] == "uncertain":
        suggestion = ("more seeds or confining levels would narrow the relation's band (or "
                      "accept a wider tolerance); otherwise " + suggestion)
    return ({"target": name, "direction": f"too_{direction}", "at_H": at,
             "relative_margin": float(margins[name][i]), "detail": text,
             "suggestion": suggestion + ". A suggestion from the literature, not a fitted "
             "result: binder content is not a parameter of these relations."}, at)


def run(design: DesignInput, out: Path | None = None) -> dict:
    """Make the design; with ``out``, write design.json and design.png there."""
    design.check()
    fits, fits_file = load_fits(Path(design.fits))
    where = str(fits_file)
    targets = similarity_targets(design.prototype, design.geometric_scale, design.unit_weight_scale)
    preds, not_assessed = fitted_predictions(fits, where, design.sigma3_MPa)
    if "ucs_MPa" in targets:
        if "c_MPa" in preds and "phi_deg" in preds:
            preds["ucs_MPa"] = ucs_prediction(preds["c_MPa"], preds["phi_deg"])
        else:
            not_assessed["ucs_MPa"] = "needs both the c and the phi relation"
    uw, reason = unit_weight_prediction(Path(design.density_table), design)
    if uw is None:
        not_assessed["unit_weight_kN_m3"] = reason
    else:
        preds["unit_weight_kN_m3"] = uw
    if "poisson_ratio" in targets:
        not_assessed["poisson_ratio"] = "no relation for Poisson's ratio (a 2D DEM gives none)"

    covered = [p.H_range for p in preds.values()]
    fitted_lo = min((r[0] for r in covered), default=0.0)
    fitted_hi = max((r[1] for r in covered), default=1.0)
    if design.H_range is not None:
        lo, hi = design.H_range
        if lo < fitted_lo - 1e-9 or hi > fitted_hi + 1e-9:
            raise InputError("H_range", [lo, hi], f"a range inside the H the relations were "
                             f"fitted over, [{fitted_lo:.3g}, {fitted_hi:.3g}]", where)
        H_range = (lo, hi)
    else:
        H_range = (fitted_lo, fitted_hi)

    windows = {n: TargetWindow(n, targets[n], design.tolerance_for(n), p,
                               p.band_factor(design.confidence))
               for n, p in preds.items() if n in targets}
    intervals, central, plausible, verdicts, details = {}, {}, {}, {}, {}
    for n, w in windows.items():
        intervals[n] = w.pieces("assured", H_range) or None
        central[n] = w.pieces("central", H_range) or None
        plausible[n] = w.pieces("plausible", H_range) or None
        verdicts[n], details[n] = _verdict(w, intervals[n], plausible[n], H_range)
    for n, why in not_assessed.items():
        verdicts[n], details[n] = "not_assessed", why

    feasible = [list(H_range)]
    for n in windows:
        feasible = _intersect(feasible, intervals[n] or [])
    assessed_all = not any(n in targets and n != "poisson_ratio" for n in not_assessed)
    common_lo = max([H_range[0]] + [w.prediction.H_range[0] for w in windows.values()])
    common_hi = min([H_range[1]] + [w.prediction.H_range[1] for w in windows.values()])
    grid = np.linspace(common_lo, common_hi, GRID_POINTS) if common_lo < common_hi else np.array([])

    chosen, why, binding, basis = None, "", None, None
    if feasible and grid.size:
        inside = np.zeros(grid.shape, bool)
        for a, b in feasible:
            inside |= (grid >= a) & (grid <= b)
        worst = np.min(np.vstack([w.relative_margin(grid) for w in windows.values()]), axis=0)
        best = int(np.argmax(np.where(inside, worst, -np.inf)))
        chosen = float(grid[best])
        limiting = min(windows, key=lambda n: windows[n].relative_margin(grid[best:best + 1])[0])
        why = (f"inside the feasible H, the H where the target nearest its tolerance limit "
               f"({limiting}, margin {worst[best]:.0%} of its tolerance) is farthest from it, "
               "uncertainty included")
        basis = "chosen_H"
    elif grid.size and windows:
        binding, at = _binding(windows, verdicts, grid)
        why = (f"no H meets every target; the recipe is given at the compromise H = {at:.3f}, "
               f"where the largest shortfall is smallest, as a starting mix for binder trials: "
               f"{binding['detail']}")
        basis = at
    if not assessed_all:
        missing = [n for n in not_assessed if n != "poisson_ratio"]
        feasible, chosen = [], None
        why = "not every target could be assessed: " + "; ".join(
            f"{n}: {not_assessed[n]}" for n in missing)
        basis = None
    conv = (design.rho_fine_g_cm3, design.rho_coarse_g_cm3)
    recipe = None
    if basis is not None:
        h = chosen if basis == "chosen_H" else basis
        recipe = {"at_dem_H": h, "meets_all_targets": basis == "chosen_H",
                  **mixture.batch_recipe(mixture.dem_to_mass_fraction(h, *conv),
                                         **design._recipe_options())}
    predicted = {}
    if recipe is not None:
        h = np.array([recipe["at_dem_H"]])
        for n, w in windows.items():
            m, s = w.prediction.mean_sd(h)
            predicted[n] = {"mean": float(m[0]), "sd": float(s[0]),
                            "band": [float(m[0] - w.k * s[0]), float(m[0] + w.k * s[0])]}

    result = {
        "inputs": _inputs_record(design),
        "similarity": {"C_L": design.geometric_scale, "C_gamma": design.unit_weight_scale,
                       "C_sigma": design.geometric_scale * design.unit_weight_scale},
        "targets": targets,
        "tolerance": {n: design.tolerance_for(n) for n in targets if n in LABELS},
        "confidence": design.confidence,
        "H_range_searched": list(H_range),
        "intervals": intervals,
        "intervals_central": central,
        "intervals_plausible": plausible,
        "verdicts": verdicts,
        "verdict_details": details,
        "feasible_H": feasible or None,
        "chosen_H": chosen,
        "chosen_H_lab": mixture.dem_to_mass_fraction(chosen, *conv) if chosen is not None else None,
        "chosen_H_why": why,
        "binding": binding,
        "predicted_at_recipe_H": predicted,
        "recipe": recipe,
        "conversions": _conversions(design, feasible, recipe),
        "relations": {n: p.source for n, p in preds.items()},
        "fits_file": _shown(where),
    }
    if out is not None:
        _write(result, windows, H_range, Path(out))
    return result


def _conversions(design: DesignInput, feasible, recipe) -> dict:
    conv = (design.rho_fine_g_cm3, design.rho_coarse_g_cm3)
    lab = [[mixture.dem_to_mass_fraction(a, *conv), mixture.dem_to_mass_fraction(b, *conv)]
           for a, b in feasible or []]
    record = {"rho_fine_g_cm3": design.rho_fine_g_cm3, "rho_coarse_g_cm3": design.rho_coarse_g_cm3,
              "dem_porosity": design.dem_porosity,
              "dem_H": "fines' share of the solid area (Eq. 2; porosity excluded)",
              "lab_H": "fines' share of the aggregate's mass, m_f / (m_f + m_c) (Eq. 1, Table 1)",
              "rule": "H_dem = (w / rho_f) / (w / rho_f + (1 - w) / rho_c) (rfca.mixture)",
              "feasible_H_lab": lab or None}
    if recipe is not None:
        h = recipe["at_dem_H"]
        record.update(recipe_dem_H=h, recipe_lab_H=recipe["mass_fraction_H"],
                      recipe_fines_share_of_specimen_area=mixture.specimen_area_share(
                          h, design.dem_porosity))
    return record


def _shown(path: str | Path) -> str:
    """A path as recorded in design.json: relative to the working directory when inside it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _inputs_record(design: DesignInput) -> dict:
    record = asdict(design)
    record["H_range"] = list(design.H_range) if design.H_range else None
    record["fits"], record["density_table"] = _shown(design.fits), _shown(design.density_table)
    return record


def _write(result: dict, windows: dict[str, TargetWindow], H_range, out: Path) -> None:
    from .report import figures
    from .workspace import write_text_atomic
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "design.json", as_json(result))
    curves = {}
    for n, w in windows.items():
        lo, hi = w.prediction.H_range
        h = np.linspace(lo, hi, 300)
        m, s = w.prediction.mean_sd(h)
        curves[n] = {"H": h, "mean": m, "lo": m - w.k * s, "hi": m + w.k * s,
                     "target": w.target, "tolerance": w.tolerance, "verdict": result["verdicts"][n],
                     "label": "{} ({})".format(*LABELS[n])}
    conv = (result["conversions"]["rho_fine_g_cm3"], result["conversions"]["rho_coarse_g_cm3"])
    recipe = result["recipe"] or {}
    fig = figures.design_windows(curves, result["feasible_H"], recipe.get("at_dem_H"),
                                 bool(recipe.get("meets_all_targets")),
                                 lambda h: mixture.dem_to_mass_fraction(np.clip(h, 0, 1), *conv),
                                 lambda w: mixture.mass_to_dem_fraction(np.clip(w, 0, 1), *conv))
    fig.savefig(out / "design.png", dpi=120)


# --- the input file and the command line --------------------------------------------------------

PROTOTYPE_KEYS = tuple(f.name for f in fields(Prototype))
TOP_KEYS = {f.name for f in fields(DesignInput)} - {"prototype", "default_tolerance"}


def from_toml(path: Path, overrides: dict | None = None) -> DesignInput:
    """A DesignInput from a TOML file (a [prototype] table and top-level keys named as the
    DesignInput fields); ``overrides`` (from the command line) win. Paths are relative to the file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise InputError("design file", str(path), "an existing TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError("TOML syntax", str(exc), "a valid TOML file", str(path)) from None
    for key in ("fits", "density_table"):
        if isinstance(data.get(key), str):
            data[key] = str((path.parent / data[key]).resolve())
    return from_mapping(data, overrides or {}, where=str(path))


def from_mapping(data: dict, overrides: dict, where: str = "design") -> DesignInput:
    """A DesignInput from plain values (TOML tables or command-line options), checked."""
    data = {**data}
    proto = {**data.pop("prototype", {}), **overrides.pop("prototype", {})}
    data.update(overrides)
    for key in proto:
        if key not in PROTOTYPE_KEYS:
            raise InputError(f"prototype.{key}", proto[key], "one of " + ", ".join(PROTOTYPE_KEYS),
                             where)
    for key in ("E_MPa", "c_MPa", "phi_deg", "unit_weight_kN_m3"):
        if proto.get(key) is None:
            raise InputError(f"prototype.{key}", "missing", "a number (the prototype rock's "
                             f"{LABELS[key][0]}, {LABELS[key][1]})", where)
    for key in data:
        if key not in TOP_KEYS:
            raise InputError(key, data[key], "one of prototype, " + ", ".join(sorted(TOP_KEYS)),
                             where)
    if "geometric_scale" not in data:
        raise InputError("geometric_scale", "missing", "the geometric scale C_L > 0", where)
    tol = data.pop("tolerance", 0.1)
    if isinstance(tol, dict):
        data["tolerance"], data["default_tolerance"] = dict(tol), tol.get("default", 0.1)
        data["tolerance"].pop("default", None)
    else:
        data["tolerance"], data["default_tolerance"] = {}, tol
    if data.get("H_range") is not None:
        data["H_range"] = tuple(data["H_range"])
    design = DesignInput(prototype=Prototype(**proto), **data)
    design.check(where)
    return design


def summary_text(result: dict) -> str:
    """A readable account of design.json."""
    def pieces(p):
        return "none" if not p else ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in p)
    s = result["similarity"]
    lines = [f"similarity: C_L = {s['C_L']:g}, C_gamma = {s['C_gamma']:g}, "
             f"C_sigma = {s['C_sigma']:g}",
             f"{'target':18s} {'value':>10s} {'tol':>5s}  {'verdict':12s} H (DEM) meeting it, "
             f"{result['confidence']:.0%} band inside the tolerance"]
    for n, v in result["targets"].items():
        tol = result["tolerance"].get(n)
        lines.append(f"{n:18s} {v:10.4g} {'' if tol is None else f'{tol:.0%}':>5s}  "
                     f"{result['verdicts'].get(n, ''):12s} {pieces(result['intervals'].get(n))}")
    lines.append(f"feasible H (DEM): {pieces(result['feasible_H'])}; laboratory H: "
                 f"{pieces(result['conversions']['feasible_H_lab'])}")
    if result["chosen_H"] is not None:
        lines.append(f"chosen H = {result['chosen_H']:.3f} (DEM) = {result['chosen_H_lab']:.3f} "
                     f"(laboratory, mass): {result['chosen_H_why']}")
    else:
        lines.append(f"no H chosen: {result['chosen_H_why']}")
    if result["binding"]:
        lines.append(f"binding: {result['binding']['detail']}; suggestion: "
                     f"{result['binding']['suggestion']}")
    r = result["recipe"]
    if r:
        m = r["masses_g"]
        lines.append(f"recipe ({'meets all targets' if r['meets_all_targets'] else 'compromise'}),"
                     f" F:Q:G:W = " + ":".join(f"{x:.0f}" for x in r["ratio_F_Q_G_W"])
                     + f"; for {r['n_specimens']} cylinders {r['diameter_mm']:g} x "
                     f"{r['height_mm']:g} mm at {r['density_g_cm3']:g} g/cm3 + "
                     f"{r['allowance']:.0%}: fly ash {m['fly_ash_g']:.1f} g, quartz sand "
                     f"{m['quartz_sand_g']:.1f} g, gypsum {m['gypsum_g']:.1f} g, water "
                     f"{m['water_g']:.1f} g ({r['total_g']:.1f} g)")
    return "\n".join(lines)
