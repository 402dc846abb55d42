"""Mohr-Coulomb fits: sigma1 = sigma_c + K sigma3 (Eq. 5), then phi and c by Eq. 6.

Standard errors come from the least-squares covariance of (sigma_c, K) and are propagated to c and
phi by the delta method. Replicate seeds at one sigma3 are independent points of the regression.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import UntrustedFit

MIN_SIGMA3_LEVELS = 3


@dataclass(frozen=True)
class MohrCoulombFit:
    sigma_c_MPa: float
    sigma_c_MPa_se: float
    K: float
    K_se: float
    R2: float
    c_MPa: float
    c_MPa_se: float
    phi_deg: float
    phi_deg_se: float
    n_points: int
    n_sigma3_levels: int

    def to_dict(self) -> dict:
        return asdict(self)


def strength_parameters(sigma_c: float, K: float) -> tuple[float, float]:
    """(c in MPa, phi in degrees) from sigma_c and K by Eq. 6; K must exceed 1."""
    if not K > 1:
        raise UntrustedFit(f"K = {K:.3g} <= 1 has no friction angle (Eq. 6 needs K > 1)")
    sin_phi = (K - 1.0) / (K + 1.0)
    phi = math.asin(sin_phi)
    return sigma_c * (1.0 - sin_phi) / (2.0 * math.cos(phi)), math.degrees(phi)


def _parameter_gradients(sigma_c: float, K: float) -> tuple[np.ndarray, np.ndarray]:
    """d(c)/d(sigma_c, K) and d(phi_deg)/d(sigma_c, K), analytically.

    With phi = asin((K-1)/(K+1)): c = sigma_c / (2 sqrt(K)) and dphi/dK = 1 / ((K+1) sqrt(K)).
    """
    dc = np.array([1.0 / (2.0 * math.sqrt(K)), -sigma_c / (4.0 * K**1.5)])
    dphi = np.array([0.0, math.degrees(1.0 / ((K + 1.0) * math.sqrt(K)))])
    return dc, dphi


def fit(sigma3_MPa, sigma1_MPa) -> MohrCoulombFit:
    """Least-squares Mohr-Coulomb fit; an UntrustedFit error instead of a number it cannot back."""
    s3 = np.asarray(sigma3_MPa, float)
    s1 = np.asarray(sigma1_MPa, float)
    if s3.shape != s1.shape or not (np.all(np.isfinite(s3)) and np.all(np.isfinite(s1))):
        raise UntrustedFit("sigma3 and sigma1 must be finite and of equal length")
    levels = len(np.unique(s3))
    if levels < MIN_SIGMA3_LEVELS:
        raise UntrustedFit(f"{levels} distinct sigma3 level(s); a Mohr-Coulomb fit needs at least "
                           f"{MIN_SIGMA3_LEVELS} to be checked by its own residuals")
    X = np.column_stack([np.ones_like(s3), s3])
    coef, *_ = np.linalg.lstsq(X, s1, rcond=None)
    residual = s1 - X @ coef
    n, p = len(s1), 2
    dof = n - p
    sigma2 = float(residual @ residual) / dof
    cov = sigma2 * np.linalg.inv(X.T @ X)
    total = float(np.sum((s1 - s1.mean()) ** 2))
    r2 = 1.0 - float(residual @ residual) / total if total > 0 else float("nan")
    sigma_c, K = float(coef[0]), float(coef[1])
    c, phi = strength_parameters(sigma_c, K)
    dc, dphi = _parameter_gradients(sigma_c, K)
    return MohrCoulombFit(
        sigma_c_MPa=sigma_c, sigma_c_MPa_se=math.sqrt(cov[0, 0]), K=K, K_se=math.sqrt(cov[1, 1]),
        R2=r2, c_MPa=c, c_MPa_se=math.sqrt(float(dc @ cov @ dc)),
        phi_deg=phi, phi_deg_se=math.sqrt(float(dphi @ cov @ dphi)),
        n_points=n, n_sigma3_levels=levels)
