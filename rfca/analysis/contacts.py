"""Contact-type statistics (section 4.4): counts, force shares, coordination number, evolution."""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..specimen import FINE

CONTACT_TYPES = ("I", "II", "III")   # coarse-coarse, fine-coarse, fine-fine (paper section 4.4.1)


def contact_type(class1: np.ndarray, class2: np.ndarray) -> np.ndarray:
    """Type I coarse-coarse, II fine-coarse, III fine-fine."""
    n_fine = (np.asarray(class1) == FINE).astype(int) + (np.asarray(class2) == FINE).astype(int)
    return np.array(CONTACT_TYPES)[n_fine]


def active(contacts: pd.DataFrame) -> pd.DataFrame:
    """The contacts Eq. 9 counts: PFC's active contacts, those pressed together (a compressive
    normal force) or holding an intact bond, whatever its force. A bond installed stress-free, as
    the cohesive deck installs its bonds, carries no force at bonding and is a contact all the
    same; a pair that only touches without a bond and without force is not."""
    return contacts[(contacts["normal_force_N"] > 0) | contacts["bonded"].astype(bool)]


def coordination_number(contacts: pd.DataFrame, n_particles: int) -> float:
    """z = 2 N_c / N_p with N_c the active contacts (Eq. 9)."""
    return 2.0 * len(active(contacts)) / n_particles


def contact_statistics(contacts: pd.DataFrame, n_particles: int) -> dict:
    """Counts of the active Type I, II and III contacts and their shares of the compressive
    normal force. Bonds in tension are active contacts; ``n_bonds_in_tension`` counts them too.
    """
    loaded = active(contacts)
    pressing = loaded["normal_force_N"].clip(lower=0.0)   # a bond's tension is no force share
    total_force = float(pressing.sum())
    stats = {"n_contacts": int(len(loaded)),
             "n_bonds_in_tension": int(((contacts["normal_force_N"] < 0) & contacts["bonded"]).sum()),
             "coordination_number": 2.0 * len(loaded) / n_particles,
             "n_particles": int(n_particles)}
    for t in CONTACT_TYPES:
        of_type = loaded["contact_type"] == t
        stats[f"n_type_{t}"] = int(of_type.sum())
        stats[f"share_type_{t}"] = of_type.sum() / len(loaded) if len(loaded) else float("nan")
        stats[f"force_share_type_{t}"] = (float(pressing[of_type].sum()) / total_force
                                          if total_force > 0 else float("nan"))
    return stats


def floaters(contacts: pd.DataFrame, n_particles: int, min_contacts: int = 3) -> int:
    """Discs with fewer than ``min_contacts`` active contacts (PFC's floaters, 3 by default):
    rattlers a genesis leaves out of the load-bearing network."""
    loaded = active(contacts)
    per_disc = pd.concat([loaded["id1"], loaded["id2"]]).value_counts()
    return int(n_particles - (per_disc >= min_contacts).sum())


def mean_contact_stress_MPa(contacts: pd.DataFrame, area_mm2: float, thickness_mm: float) -> float:
    """The mean stress the contact forces hold, sum(f_n l) / (2 A t) with the branch length l =
    R1 + R2 (compression positive): at bonding, the stress a genesis locks into the specimen."""
    moment = (contacts["normal_force_N"] * (contacts["r1_mm"] + contacts["r2_mm"])).sum()   # N mm
    return float(moment / (2.0 * area_mm2 * thickness_mm))


def evolution(snapshots: dict[str, pd.DataFrame], strains: dict[str, float],
              n_particles: int) -> pd.DataFrame:
    """One row per snapshot, ordered by axial strain: how the contact network changes."""
    rows = [dict(label=label, axial_strain=strains[label], **contact_statistics(df, n_particles))
            for label, df in snapshots.items()]
    return pd.DataFrame(rows).sort_values("axial_strain", kind="stable").reset_index(drop=True)
