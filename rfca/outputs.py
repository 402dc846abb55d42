"""Engine-neutral raw outputs (SI) -> the user's tables (MPa, mm) and result.json. Pure functions."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .analysis import curves
from .analysis.contacts import (CONTACT_TYPES, contact_type, coordination_number, floaters,
                                mean_contact_stress_MPa)
from .engines.base import EngineOutputs
from .errors import ParseError
from .specimen import COARSE, FINE

MPA, MM = 1e6, 1e-3
BREAK_MODES = ("tensile", "shear")


def _classes(particles: pd.DataFrame) -> pd.Series:
    return particles.set_index("id")["class"]


def contacts_table(raw: pd.DataFrame, particles: pd.DataFrame) -> pd.DataFrame:
    cls = _classes(particles)
    return pd.DataFrame({
        "id1": raw["id1"], "id2": raw["id2"],
        "r1_mm": raw["r1_m"] / MM, "r2_mm": raw["r2_m"] / MM,
        "x_mm": raw["x_m"] / MM, "y_mm": raw["y_m"] / MM,
        "contact_type": contact_type(cls.loc[raw["id1"]].to_numpy(), cls.loc[raw["id2"]].to_numpy()),
        "normal_force_N": raw["fn_N"],
        "bonded": raw["bonded"].astype(bool),
    })


def cracks_table(raw: pd.DataFrame, particles: pd.DataFrame) -> pd.DataFrame:
    cls = _classes(particles)
    return pd.DataFrame({
        "id1": raw["id1"], "id2": raw["id2"],
        "x_mm": raw["x_m"] / MM, "y_mm": raw["y_m"] / MM,
        "axial_strain": raw["axial_strain"], "time_s": raw["time_s"], "iter": raw["iter"],
        "mode": raw["mode"].astype(str),
        "contact_type": contact_type(cls.loc[raw["id1"]].to_numpy(), cls.loc[raw["id2"]].to_numpy()),
    })


def curve_table(raw: pd.DataFrame, cracks: pd.DataFrame) -> pd.DataFrame:
    """The stress-strain curve with cumulative broken bonds by contact type and by mode."""
    curve = pd.DataFrame({
        "axial_strain": raw["axial_strain"],
        "lateral_strain": raw["lateral_strain"],
        "volumetric_strain": raw["axial_strain"] + raw["lateral_strain"],  # 2D: area strain
        "sigma1_MPa": raw["sigma_axial_Pa"] / MPA,
        "sigma3_MPa": raw["sigma_lateral_Pa"] / MPA,
        "deviator_MPa": (raw["sigma_axial_Pa"] - raw["sigma_lateral_Pa"]) / MPA,
        # the internal gauge: strain of the central region from its discs' displacements
        "axial_strain_gauge": raw["gauge_axial_strain"],
        "lateral_strain_gauge": raw["gauge_lateral_strain"],
        "unbalanced_force": raw["unbalanced_force"],
        "inertial_number": raw["inertial_number"],
        "iter": raw["iter"], "time_s": raw["time_s"],
    })
    iters = raw["iter"].to_numpy()
    break_iters = np.sort(cracks["iter"].to_numpy())
    curve["bonds_broken"] = np.searchsorted(break_iters, iters, side="right")
    if "bonds_broken_scanned" in raw:
        # the deck's own running count: every bond it found broken must be in the breaks list
        short = curve["bonds_broken"] < raw["bonds_broken_scanned"]
        if short.any():
            i = int(np.argmax(short.to_numpy()))
            raise ParseError(f"the engine counted {int(raw['bonds_broken_scanned'].iloc[i])} broken "
                             f"bonds by iteration {int(iters[i])} but its breaks list holds "
                             f"{int(curve['bonds_broken'].iloc[i])}: the breaks output is incomplete")
    for column, values in (("mode", BREAK_MODES), ("contact_type", CONTACT_TYPES)):
        for value in values:
            sub = np.sort(cracks.loc[cracks[column] == value, "iter"].to_numpy())
            curve[f"bonds_broken_{value}"] = np.searchsorted(sub, iters, side="right")
    return curve


def loading_branch(curve: pd.DataFrame, test: str,
                   strain: str = "axial_strain") -> tuple[np.ndarray, np.ndarray]:
    """(strain, load) positive in the loading direction: the deviator, or the tensile stress;
    ``strain`` names the curve's axial strain measure (platens or grips, or the gauge)."""
    sign = -1.0 if test == "tension" else 1.0
    return sign * curve[strain].to_numpy(), sign * curve["deviator_MPa"].to_numpy()


def result_record(out: EngineOutputs, curve: pd.DataFrame, contacts: dict[str, pd.DataFrame],
                  cracks: pd.DataFrame, test: str, seed: int) -> dict:
    """result.json: the run's headline numbers, every name carrying its unit."""
    strain, load = loading_branch(curve, test)
    peak_load, strain_at_peak, i_peak = curves.peak(strain, load)
    # the paper's peak strength is sigma1 at failure (sigma_c + K sigma3); in tension, the tensile
    # strength as a positive number
    peak_strength = peak_load if test == "tension" else float(curve["sigma1_MPa"].iloc[i_peak])
    modulus = curves.elastic_modulus(strain, load)
    gauge_strain, _ = loading_branch(curve, test, "axial_strain_gauge")
    gauge = curves.elastic_modulus(gauge_strain, load)
    gauge_lateral, _ = loading_branch(curve, test, "lateral_strain_gauge")
    poisson = curves.poisson_ratio(gauge_strain, gauge_lateral, load)
    particles = out.particles
    n = len(particles)
    area = math.pi * float(np.sum(particles["r_m"] ** 2))
    width, height = out.summary["width_m"], out.summary["height_m"]
    bonded = contacts["bonded"]
    at_half = contacts.get("s0.5MPa")   # the paper counts its contacts at 0.5 MPa (section 4.4.2)
    return {
        "status": "done",
        "test": test,
        "E_MPa": _finite(modulus.E_MPa),
        "E_R2": _finite(modulus.R2),
        "E_method": f"{modulus.method} over {curves.REGRESSION_WINDOW[0]:.0%}-"
                    f"{curves.REGRESSION_WINDOW[1]:.0%} of peak on the first rise",
        # the same regression against the internal gauge's strain (docs/methods.md)
        "E_gauge_MPa": _finite(gauge.E_MPa),
        "E_gauge_R2": _finite(gauge.R2),
        "poisson_ratio_gauge": _finite(poisson),
        "gauge_discs": int(out.summary["gauge_discs"]),
        "peak_MPa": peak_strength,
        "peak_deviator_MPa": peak_load,
        "axial_strain_at_peak": strain_at_peak,
        "residual_MPa": _finite(curves.residual_strength(strain, load)),
        "brittleness": _finite(curves.brittleness(strain, load, modulus.E_MPa)),
        "sigma3_MPa_mean": float(curve["sigma3_MPa"].mean()),
        "n_particles": n,
        "n_fine": int((particles["class"] == FINE).sum()),
        "n_coarse": int((particles["class"] == COARSE).sum()),
        "porosity": 1.0 - area / (width * height),
        "n_bonds_initial": int(out.summary["n_bonds_initial"]),
        "n_bonds_broken": int(len(cracks)),
        "n_bonds_broken_tensile": int((cracks["mode"] == "tensile").sum()),
        "n_bonds_broken_shear": int((cracks["mode"] == "shear").sum()),
        "coordination_number": coordination_number(bonded, n),
        "coordination_number_at_0.5MPa": None if at_half is None else coordination_number(at_half, n),
        # the genesis, read at bonding: PFC's floaters (fewer than 3 loaded contacts) and the
        # stress the contacts hold (what the genesis locks in)
        "floater_share_at_bonding": floaters(bonded, n) / n,
        "locked_in_stress_MPa": mean_contact_stress_MPa(bonded, width * height * 1e6,
                                                        out.summary["thickness_m"] * 1e3)
        if "thickness_m" in out.summary else None,
        # over the loaded part (load >= 10% of peak): near zero stress I = rate d sqrt(rho/p) diverges
        "inertial_number_max": float(curve["inertial_number"][load >= 0.1 * peak_load].max()),
        "unbalanced_force_max": float(curve["unbalanced_force"][load >= 0.1 * peak_load].max()),
        "stop_reason": out.summary["stop_reason"],
        "engine": out.summary["engine"],
        "engine_version": out.summary["engine_version"],
        "seed": seed,
        "wall_time_s": float(out.summary["wall_time_s"]),
        "steps": int(out.summary["steps"]),
        "timestep_s": float(out.summary["timestep_s"]),
    }


def _finite(x: float) -> float | None:
    """JSON has no NaN: an undefined number is null."""
    return float(x) if x is not None and math.isfinite(x) else None
