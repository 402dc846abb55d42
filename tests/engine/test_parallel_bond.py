"""PFC's linear parallel bond in real YADE runs on two and three discs, each loaded to failure and
compared with its closed form (Potyondy and Cundall 2004): tension, shear, shear under
compression, pure bending and a three-disc cantilever."""
from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import pytest

from rfca.engines.yade import CONTROLS, Yade
from rfca.materials import Material, ModelOptions
from tests.conftest import requires_yade

pytestmark = [pytest.mark.engine, requires_yade]

MATERIAL = Material()                 # Table 3: E_c 75 MPa, E_b 296 MPa, 0.3 / 1.5 MPa, 30 deg
T = MATERIAL.thickness_mm * 1e-3
SIGMA_C = MATERIAL.bond_tensile_strength_MPa * 1e6
COHESION = MATERIAL.bond_cohesion_MPa * 1e6
TAN_PHI = math.tan(math.radians(MATERIAL.friction_angle_deg))
R = 0.5e-3                            # disc radius, m


def bond_check(tmp_path: Path, case: str, *, r1: float = R, r2: float = R, beta: float = 1.0,
               multiplier: float = 1.0, release: bool = False, **load) -> dict:
    """Render and run bond_check.py for one case; its record."""
    engine = Yade()
    options = ModelOptions(bond_model="parallel", bond_moment_factor=beta,
                           bond_radius_multiplier=multiplier, contact_release=release)
    deck = engine.bond_check_inputs(case, MATERIAL, options, radius1_mm=r1 * 1e3,
                                    radius2_mm=r2 * 1e3, **load)
    workdir = tmp_path / f"{case}-{'released' if release else 'locked'}"
    workdir.mkdir()
    (workdir / "bond_check.py").write_text(deck["bond_check.py"])
    done = subprocess.run(engine.argv(engine.profile(), "bond_check.py"), cwd=workdir,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return json.loads((workdir / "bond_check.json").read_text())


def bond_geometry(r1: float, r2: float, multiplier: float) -> tuple[float, float, float]:
    """PFC's bond radius, area and second moment of area for unit-thickness discs."""
    rb = multiplier * min(r1, r2)
    return rb, 2.0 * rb * T, 2.0 * rb ** 3 * T / 3.0


def bond_normal_stiffness(r1: float, r2: float, multiplier: float) -> float:
    """kn_b = E_b A / (R1 + R2), N/m."""
    return MATERIAL.bond_modulus_MPa * 1e6 * bond_geometry(r1, r2, multiplier)[1] / (r1 + r2)


@pytest.mark.parametrize("r2, multiplier", [(R, 1.0), (2 * R, 1.0), (R, 0.5)])
def test_a_bond_in_tension_breaks_at_its_tensile_strength_times_its_area(tmp_path, r2,
                                                                          multiplier):
    out = bond_check(tmp_path, "tension", r2=r2, multiplier=multiplier, speed_m_s=1e-3)
    _, area, _ = bond_geometry(R, r2, multiplier)
    last = out["history"][-1]
    assert out["mode"] == "tensile"
    # the linear contact carries no tension: the pull is the bond's alone, at its stiffness
    assert last["force_x_N"] == pytest.approx(SIGMA_C * area, rel=0.01)
    slope = last["force_x_N"] / last["displacement_x_m"]
    assert slope == pytest.approx(bond_normal_stiffness(R, r2, multiplier), rel=0.01)
    # broken: force, moment and stiffness gone, and the discs apart
    assert out["after_break"] is None and out["after_break_force_on_a_N"] == 0.0


def test_a_bond_in_shear_breaks_at_its_cohesion_times_its_area(tmp_path):
    out = bond_check(tmp_path, "shear", speed_m_s=1e-3)
    _, area, _ = bond_geometry(R, R, 1.0)
    last = out["history"][-1]
    # the discs' centres move apart as b slides across: the bond's normal force from that
    # geometry, u = 2R - sqrt(4R^2 + dy^2) (tension), enters c + sigma tan(phi)
    u = 2 * R - math.hypot(2 * R, last["displacement_y_m"])
    sigma = bond_normal_stiffness(R, R, 1.0) * u / area
    assert out["mode"] == "shear"
    assert abs(last["force_y_N"]) == pytest.approx(area * (COHESION + sigma * TAN_PHI), rel=0.01)


def test_compression_raises_the_shear_strength_by_the_bonds_share_of_the_normal_force(tmp_path):
    compression = 2e-7   # m, b pressed onto a before it slides
    out = bond_check(tmp_path, "shear_compressed", speed_m_s=1e-3, compression_mm=compression * 1e3)
    _, area, _ = bond_geometry(R, R, 1.0)
    bond = out["bonds"][0]
    last = out["history"][-1]
    u = 2 * R - math.hypot(2 * R - out["compressed_by_m"], last["displacement_y_m"])
    assert u > 0   # the contact acts in parallel: both share the shear by their stiffness
    sigma = bond["kn_bond_N_m"] * u / area
    total_over_bond = (bond["ks_bond_N_m"] + bond["ks_contact_N_m"]) / bond["ks_bond_N_m"]
    assert out["mode"] == "shear"
    assert abs(last["force_y_N"]) == pytest.approx(
        total_over_bond * area * (COHESION + sigma * TAN_PHI), rel=0.01)
    # what remains is the linear contact alone: its stiffness, its force kn_c u, no moment
    left = out["after_break"]
    assert left["kn_N_m"] == pytest.approx(bond["kn_contact_N_m"], rel=1e-9)
    assert left["normal_force_N"] == pytest.approx(bond["kn_contact_N_m"] * left["penetration_m"],
                                                   rel=1e-6)
    assert left["moment_Nm"] == 0.0


@pytest.mark.parametrize("beta", [1.0, 0.5])
def test_a_bond_in_pure_bending_breaks_where_beta_m_r_over_i_reaches_its_strength(tmp_path, beta):
    out = bond_check(tmp_path, "bending", beta=beta, spin_rad_s=0.25, update_interval=1)
    rb, area, inertia = bond_geometry(R, R, 1.0)
    last = out["history"][-1]
    assert out["mode"] == "tensile"
    assert last["moment_bending_Nm"] == pytest.approx(SIGMA_C * inertia / (beta * rb), rel=0.01)
    # bending stiffness kn_b I / A: the moment over the relative rotation
    assert last["moment_bending_Nm"] / last["rotation_rad"] == pytest.approx(
        bond_normal_stiffness(R, R, 1.0) / area * inertia, rel=0.01)


def test_the_deck_update_interval_lags_the_bending_break_by_at_most_its_share_of_the_load(tmp_path):
    """The moment enters YADE's per-step check through the deck's update: between updates the
    moment grows by at most interval / steps-to-break of its breaking value."""
    out = bond_check(tmp_path, "bending", spin_rad_s=0.25)
    rb, _, inertia = bond_geometry(R, R, 1.0)
    closed_form = SIGMA_C * inertia / rb
    overshoot = out["history"][-1]["moment_bending_Nm"] / closed_form - 1.0
    assert 0.0 <= overshoot <= CONTROLS["pbond_update_interval"] / out["steps"] + 1e-3


def test_a_three_disc_cantilever_breaks_at_its_root_under_the_closed_form_end_load(tmp_path):
    out = bond_check(tmp_path, "cantilever", force_rate_N_s=1.5)
    rb, _, inertia = bond_geometry(R, R, 1.0)
    arm = 3 * R   # from the root contact to the loaded disc's centre
    assert out["broken_pair"] == [0, 1] and out["mode"] == "tensile"
    assert out["history"][-1]["applied_force_N"] == pytest.approx(
        SIGMA_C * inertia / (rb * arm), rel=0.01)


OVERLAP = 1e-5   # m, the discs' overlap at bonding: a densified genesis leaves such overlaps


def test_a_released_contact_locks_in_no_force_and_springs_no_push_after_its_bond_breaks(tmp_path):
    """With contact_release the contact's reference is the overlap at bonding: no force at the
    start, the bond breaks at its strength, and the discs, still overlapping, push nothing after.
    Without it the same pair starts with kn_c u0 locked in and pushes again after the break."""
    _, area, _ = bond_geometry(R, R, 1.0)
    released = bond_check(tmp_path, "tension", release=True, speed_m_s=1e-3,
                          initial_overlap_mm=OVERLAP * 1e3)
    bond, history = released["bonds"][0], released["history"]
    assert bond["contact_reference_m"] == pytest.approx(OVERLAP, rel=1e-9)
    assert history[0]["force_x_N"] == pytest.approx(0.0, abs=1e-12)
    assert released["mode"] == "tensile"
    assert abs(history[-1]["force_x_N"]) == pytest.approx(SIGMA_C * area, rel=0.01)
    half = next(h for h in history if abs(h["force_x_N"]) >= 0.5 * SIGMA_C * area)
    assert abs(half["force_x_N"] / half["displacement_x_m"]) == pytest.approx(
        bond_normal_stiffness(R, R, 1.0), rel=0.01)
    left = released["after_break"]
    assert left["penetration_m"] > 0.5 * OVERLAP        # the discs still overlap
    assert left["kn_N_m"] == pytest.approx(bond["kn_contact_N_m"], rel=1e-9)
    assert left["normal_force_N"] == 0.0 and released["after_break_force_on_a_N"] == 0.0

    locked = bond_check(tmp_path, "tension", speed_m_s=1e-3, initial_overlap_mm=OVERLAP * 1e3)
    kn_c = locked["bonds"][0]["kn_contact_N_m"]
    assert abs(locked["history"][0]["force_x_N"]) == pytest.approx(kn_c * OVERLAP, rel=0.01)
    assert locked["after_break_force_on_a_N"] == pytest.approx(
        kn_c * locked["after_break"]["penetration_m"], rel=0.01)


def test_a_released_bond_in_shear_breaks_at_its_cohesion_and_its_tension_from_the_geometry(tmp_path):
    out = bond_check(tmp_path, "shear", release=True, speed_m_s=1e-3,
                     initial_overlap_mm=OVERLAP * 1e3)
    _, area, _ = bond_geometry(R, R, 1.0)
    last = out["history"][-1]
    # the contact's reference is the overlap, so b sliding across stretches the bond alone
    centres = 2 * R - OVERLAP
    u = centres - math.hypot(centres, last["displacement_y_m"])
    sigma = bond_normal_stiffness(R, R, 1.0) * u / area
    assert out["mode"] == "shear"
    assert abs(last["force_y_N"]) == pytest.approx(area * (COHESION + sigma * TAN_PHI), rel=0.01)
    assert out["after_break_force_on_a_N"] < 0.01 * area * COHESION
