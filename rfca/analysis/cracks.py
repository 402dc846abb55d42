"""Crack statistics from broken bonds: counts against strain, macro-crack orientation and kind.

Orientation method (docs/methods.md): the broken-bond positions are scaled by the specimen's width
and height, their covariance's principal axis gives the crack band's direction, and the ratio of
its two eigenvalues how elongated the cloud is. The direction is turned back into physical
coordinates and reported as an angle from the horizontal in [0, 180) degrees. A cloud with an
eigenvalue ratio below ``DIFFUSE_RATIO`` is ``diffuse``; one within ``SPLIT_TOLERANCE_DEG`` of
vertical is ``axial splitting``; otherwise it is an inclined ``shear`` band.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ..outputs import BREAK_MODES
from .contacts import CONTACT_TYPES

DIFFUSE_RATIO = 2.0
SPLIT_TOLERANCE_DEG = 15.0


def broken_versus_strain(cracks: pd.DataFrame, n_points: int = 50) -> pd.DataFrame:
    """Cumulative broken bonds at evenly spaced strains, in total, by mode and by contact type."""
    strain = cracks["axial_strain"].abs().to_numpy()
    grid = np.linspace(0.0, strain.max() if len(strain) else 0.0, n_points)
    table = {"axial_strain_abs": grid,
             "broken": np.searchsorted(np.sort(strain), grid, side="right")}
    for column, values in (("mode", BREAK_MODES), ("contact_type", CONTACT_TYPES)):
        for value in values:
            sub = np.sort(strain[cracks[column].to_numpy() == value])
            table[f"broken_{value}"] = np.searchsorted(sub, grid, side="right")
    return pd.DataFrame(table)


def macro_crack(cracks: pd.DataFrame, width_mm: float, height_mm: float) -> dict:
    """Dominant orientation of the broken bonds and its classification."""
    if len(cracks) < 5:
        return {"orientation_deg": None, "elongation": None, "kind": "too few cracks",
                "n_cracks": int(len(cracks))}
    xy = np.column_stack([cracks["x_mm"] / width_mm, cracks["y_mm"] / height_mm])
    eigval, eigvec = np.linalg.eigh(np.cov(xy.T))
    ratio = float(eigval[1] / eigval[0]) if eigval[0] > 0 else float("inf")
    direction = eigvec[:, 1] * np.array([width_mm, height_mm])
    angle = math.degrees(math.atan2(direction[1], direction[0])) % 180.0
    if ratio < DIFFUSE_RATIO:
        kind = "diffuse"
    elif abs(angle - 90.0) <= SPLIT_TOLERANCE_DEG:
        kind = "axial splitting"
    else:
        kind = "shear"
    return {"orientation_deg": angle, "elongation": ratio, "kind": kind,
            "n_cracks": int(len(cracks))}
