"""Each target against its prediction over H: the margins and the H pieces where it is met
(`TargetWindow`), its verdict, and where no H meets every target the compromise H and the target
binding there, with a suggestion from the literature."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy import optimize

from .inputs import LABELS
from .predictions import Prediction

GRID_POINTS = 601   # H step 0.001 on [0.1, 0.7]; piece ends are refined by root finding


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


def intersect(a: list[list[float]], b: list[list[float]]) -> list[list[float]]:
    """The H pieces common to ``a`` and ``b``."""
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


def verdict(win: TargetWindow, assured, plausible, H_range) -> tuple[str, str]:
    """A target's verdict (met, edge, uncertain, unreachable) from its assured and plausible H
    pieces, and why."""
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


def compromise(windows: dict[str, TargetWindow], verdicts: dict[str, str],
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
