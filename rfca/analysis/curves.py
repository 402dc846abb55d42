"""Per-curve quantities: elastic modulus by a named method, peak, residual strength, brittleness.

All functions take the loading branch as (strain, load) arrays with the load positive in the
direction of loading: the deviator sigma1 - sigma3 in compression, the tensile stress in tension,
and strain likewise positive. Pure functions: no engine, no files.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

E_METHODS = ("regression", "tangent50", "secant50")
# Regression window on the pre-peak branch, as fractions of the peak load (documented in docs/methods.md).
REGRESSION_WINDOW = (0.2, 0.6)


@dataclass(frozen=True)
class Modulus:
    E_MPa: float
    R2: float
    method: str
    n_points: int


def peak(strain: np.ndarray, load: np.ndarray) -> tuple[float, float, int]:
    """(peak load, strain at peak, index of the peak)."""
    i = int(np.argmax(load))
    return float(load[i]), float(strain[i]), i


def _linear_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Slope and R^2 of a least-squares line; NaN for points that define none (a strain that
    does not move, or is not finite: a gauge that lost its discs)."""
    if not (np.isfinite(x).all() and np.isfinite(y).all()) or np.ptp(x) == 0:
        return float("nan"), float("nan")
    slope, intercept = np.polyfit(x, y, 1)
    residual = y - (slope * x + intercept)
    total = np.sum((y - y.mean()) ** 2)
    r2 = 1.0 - float(np.sum(residual**2) / total) if total > 0 else float("nan")
    return float(slope), r2


def elastic_modulus(strain: np.ndarray, load: np.ndarray, method: str = "regression",
                    window: tuple[float, float] = REGRESSION_WINDOW) -> Modulus:
    """Elastic modulus (MPa if the load is in MPa) from the pre-peak branch.

    regression: least-squares slope over the points of the first rise (up to the first point
    reaching the window's top) whose load lies in ``window`` times the peak;
    tangent50: slope of a local fit over 40-60% of the peak (ISRM's tangent modulus at 50%);
    secant50: load / strain at the first point reaching 50% of the peak.
    """
    if method not in E_METHODS:
        raise InputError("method", method, ", ".join(E_METHODS))
    strain, load = np.asarray(strain, float), np.asarray(load, float)
    p, _, ip = peak(strain, load)
    pre_s, pre_l = strain[: ip + 1], load[: ip + 1]
    if method == "secant50":
        j = int(np.argmax(pre_l >= 0.5 * p))
        e = pre_l[j] / pre_s[j] if pre_s[j] > 0 else float("nan")
        return Modulus(float(e), float("nan"), method, 1)
    lo, hi = window if method == "regression" else (0.4, 0.6)
    mask = _first_rise(pre_l, lo * p, hi * p)
    if mask.sum() < 3:
        return Modulus(float("nan"), float("nan"), method, int(mask.sum()))
    slope, r2 = _linear_fit(pre_s[mask], pre_l[mask])
    return Modulus(slope, r2, method, int(mask.sum()))


def _first_rise(load: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The points with lo <= load <= hi up to the first one that reaches hi: the elastic branch
    is the first rise, not a re-loading after an early crack (a small specimen can crack, drop
    and climb to a higher peak)."""
    reach = np.nonzero(load >= hi)[0]
    end = int(reach[0]) + 1 if len(reach) else len(load)
    mask = np.zeros(len(load), bool)
    mask[:end] = (load[:end] >= lo) & (load[:end] <= hi)
    return mask


def poisson_ratio(strain: np.ndarray, lateral: np.ndarray, load: np.ndarray,
                  window: tuple[float, float] = REGRESSION_WINDOW) -> float:
    """Poisson's ratio -d(lateral)/d(axial strain) over the same pre-peak window as the modulus
    (both strains signed as ``strain``, positive in the loading direction); NaN on too few points."""
    strain, lateral, load = (np.asarray(a, float) for a in (strain, lateral, load))
    p, _, ip = peak(strain, load)
    mask = np.zeros(len(load), bool)
    mask[: ip + 1] = _first_rise(load[: ip + 1], window[0] * p, window[1] * p)
    if mask.sum() < 3 or np.ptp(strain[mask]) == 0:
        return float("nan")
    return -_linear_fit(strain[mask], lateral[mask])[0]


def residual_strength(strain: np.ndarray, load: np.ndarray, tail: float = 0.1) -> float:
    """Mean load over the last ``tail`` fraction of the post-peak strain range (NaN if no post-peak)."""
    strain, load = np.asarray(strain, float), np.asarray(load, float)
    _, s_peak, ip = peak(strain, load)
    if ip >= len(load) - 1:
        return float("nan")
    cut = strain[-1] - tail * (strain[-1] - s_peak)
    return float(load[(strain >= cut) & (np.arange(len(load)) > ip)].mean())


def brittleness(strain: np.ndarray, load: np.ndarray, modulus_MPa: float) -> float:
    """Post-peak drop modulus over elastic modulus, |M| / E, from the peak to 80% of it.

    Above about 1 the specimen loses strength faster than it gained it (brittle, a steep drop);
    well below 1 it softens slowly. NaN when the load never falls to 80% of the peak.
    """
    strain, load = np.asarray(strain, float), np.asarray(load, float)
    p, s_peak, ip = peak(strain, load)
    post = np.nonzero((np.arange(len(load)) > ip) & (load <= 0.8 * p))[0]
    if len(post) == 0 or not np.isfinite(modulus_MPa) or modulus_MPa <= 0:
        return float("nan")
    j = post[0]
    d_strain = strain[j] - s_peak
    if d_strain <= 0:
        return float("inf")
    return float((p - load[j]) / d_strain / modulus_MPa)
