"""Write campaigns/data/relations_cui2025.json: the paper's relations (Cui et al. 2025, Eq. 4, 7,
8) as a fits.json that ``rfca design`` reads, with the uncertainty the paper lets us estimate, and
the Fig. 9 peaks that ``rfca.analysis.study.against_paper`` compares a campaign with.

The paper prints coefficients only. For c (Eq. 7) and phi (Eq. 8) it also prints the points they
were fitted to (Table 5), so their parameter covariance is the one a least-squares fit of the
printed form to Table 5 has at the printed coefficients: s^2 (J^T J)^-1, s^2 = SSE / (n - p).
Eq. 8's breakpoint (H = 0.2) was chosen by the authors and is held fixed (zero variance); rfca's
continuous piecewise form is used, whose upper branch differs from the printed intercept
31.67 by 0.06 deg. E's points (Fig. 7) are not tabulated, so Eq. 4 comes without covariance and
the design uses it as exact, saying so. Rerun with
``.venv/bin/python scripts/paper_relations.py`` (a unit test checks the committed file matches).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from rfca.analysis import relations  # noqa: E402
from rfca.analysis.study import as_json  # noqa: E402

OUT = ROOT / "campaigns" / "data" / "relations_cui2025.json"
TABLE5 = pd.DataFrame({   # Table 5 (also in the paper's shared reference dem_mohr_coulomb.csv)
    "fine_fraction": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7],
    "sigma_c_MPa": [1.49, 1.53, 1.66, 1.90, 2.21, 2.39, 2.46],
    "K": [4.29, 3.67, 3.96, 4.27, 4.57, 4.81, 5.39],
    "c_MPa": [0.359, 0.400, 0.418, 0.459, 0.516, 0.544, 0.530],
    "phi_deg": [38.5, 34.9, 36.6, 38.4, 39.9, 41.0, 43.4]})
PRINTED = {
    "E_MPa": ("eq4", {"a1": 8.54, "a2": 0.33, "a3": 24.34, "a4": -1.64, "a5": 366.63}),
    "c_MPa": ("linear_c_MPa", {"slope": 0.322, "intercept": 0.332}),
    "phi_deg": ("piecewise_phi_deg", {"slope_below": -35.858, "intercept_below": 42.043,
                                      "slope_above": 16.325, "breakpoint_H": 0.2}),
}
# the peak strengths sigma1 the text quotes (section 4.3.1), read off Fig. 9
PEAKS = [{"fine_fraction": h, "sigma3_MPa": s3, "peak_MPa": v, "source": "Fig. 9, section 4.3.1"}
         for h, s3, v in ((0.1, 0.0, 1.15), (0.7, 0.0, 1.95), (0.1, 0.8, 4.76), (0.7, 0.8, 6.49))]
H_RANGE, SIGMA3_RANGE = [0.1, 0.7], [0.0, 0.8]


def covariance_at(form: relations.Form, params: dict, h: np.ndarray, y: np.ndarray,
                  fixed: tuple[str, ...] = ()) -> tuple[np.ndarray, float, int]:
    """Least-squares covariance of the free parameters at the given ones (fixed ones: zero)."""
    p = np.array([params[k] for k in form.params], float)
    free = [i for i, k in enumerate(form.params) if k not in fixed]
    jac = np.empty((len(h), len(free)))
    for col, i in enumerate(free):
        step = 1e-6 * max(abs(p[i]), 1.0)
        up, down = p.copy(), p.copy()
        up[i] += step
        down[i] -= step
        jac[:, col] = (form.func((h,), *up) - form.func((h,), *down)) / (2 * step)
    resid = y - form.func((h,), *p)
    dof = len(h) - len(free)
    cov_free = float(resid @ resid) / dof * np.linalg.inv(jac.T @ jac)
    cov = np.zeros((len(p), len(p)))
    cov[np.ix_(free, free)] = cov_free
    r2 = 1.0 - float(resid @ resid) / float(np.sum((y - y.mean()) ** 2))
    return cov, r2, dof


def build() -> dict:
    rels = {}
    h = TABLE5["fine_fraction"].to_numpy(float)
    for q, (form_name, params) in PRINTED.items():
        form = relations.FORMS[form_name]
        rel = {"form": form_name, "quantity": q, "equation": form.equation, "params": params,
               "ranges": {"fine_fraction": H_RANGE}}
        if q == "E_MPa":
            rel.update(ranges={"fine_fraction": H_RANGE, "sigma3_MPa": SIGMA3_RANGE}, R2=0.993,
                       n_points=None, params_se=None, params_cov=None,
                       uncertainty_note="none stated by the paper (Eq. 4's points, Fig. 7, are "
                       "not tabulated): the central relation only")
        else:
            fixed = ("breakpoint_H",) if q == "phi_deg" else ()
            cov, r2, dof = covariance_at(form, params, h, TABLE5[q].to_numpy(float), fixed)
            rel.update(R2=r2, n_points=len(h), dof=dof, params_cov=cov.tolist(),
                       params_se=dict(zip(form.params, np.sqrt(np.diag(cov)).tolist())),
                       uncertainty_note="least-squares covariance of the printed form at the "
                       "printed coefficients, from Table 5's points" +
                       ("; breakpoint held at the paper's 0.2" if fixed else ""))
        rels[q] = rel
    return {"source": "Cui et al. 2025, Appl. Sci. 15, 3540: Eq. 4, 7, 8 and Table 5; "
                      "written by scripts/paper_relations.py",
            "mohr_coulomb": TABLE5.assign(source="Table 5").to_dict("records"),
            "peaks": PEAKS, "relations": rels, "warnings": []}


if __name__ == "__main__":
    OUT.write_text(as_json(build()))
    print(f"wrote {OUT}")
