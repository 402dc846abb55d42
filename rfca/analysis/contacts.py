"""Contact-type statistics (section 4.4): counts, force shares, coordination number, evolution."""
from __future__ import annotations

import pandas as pd

from ..outputs import CONTACT_TYPES, coordination_number


def contact_statistics(contacts: pd.DataFrame, n_particles: int) -> dict:
    """Counts and share of the compressive normal force carried by Type I, II and III contacts.

    Only contacts carrying a compressive normal force count as contacts (Eq. 9's N_c); bonds in
    tension are counted separately as ``n_bonds_in_tension``.
    """
    loaded = contacts[contacts["normal_force_N"] > 0]
    total_force = float(loaded["normal_force_N"].sum())
    stats = {"n_contacts": int(len(loaded)),
             "n_bonds_in_tension": int(((contacts["normal_force_N"] < 0) & contacts["bonded"]).sum()),
             "coordination_number": coordination_number(contacts, n_particles),
             "n_particles": int(n_particles)}
    for t in CONTACT_TYPES:
        of_type = loaded[loaded["contact_type"] == t]
        stats[f"n_type_{t}"] = int(len(of_type))
        stats[f"share_type_{t}"] = len(of_type) / len(loaded) if len(loaded) else float("nan")
        stats[f"force_share_type_{t}"] = (float(of_type["normal_force_N"].sum()) / total_force
                                          if total_force > 0 else float("nan"))
    return stats


def evolution(snapshots: dict[str, pd.DataFrame], strains: dict[str, float],
              n_particles: int) -> pd.DataFrame:
    """One row per snapshot, ordered by axial strain: how the contact network changes."""
    rows = [dict(label=label, axial_strain=strains[label], **contact_statistics(df, n_particles))
            for label, df in snapshots.items()]
    return pd.DataFrame(rows).sort_values("axial_strain", kind="stable").reset_index(drop=True)
