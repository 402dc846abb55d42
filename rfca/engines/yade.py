"""Everything rfca knows about YADE: the parameter mapping, the decks, the launch, the outputs.

Mapping (docs/mapping.md): in PFC2D a contact or parallel bond of modulus E between discs of radii
R1, R2 and out-of-plane thickness t has normal stiffness k = E * 2 min(R) t / (R1 + R2). YADE gives
new contacts kn = 2 Ea Ra Eb Rb / (Ea Ra + Eb Rb); with a per-class Young's modulus
E_class = E_contact * t / R_class this equals E_contact * t for two discs of the class's mean
radius, which is PFC2D's value for equal discs. At bonding the deck overwrites every bonded
contact's kn, ks and strengths with the PFC2D form exactly.
"""
from __future__ import annotations

import functools
import math
import re
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import pandas as pd

from ..errors import EngineNotFound, ParseError
from ..materials import Material, ModelOptions
from ..specimen import (PACKING_FILE, REFERENCE_FINE_FRACTION, SpecimenSpec,
                        perimeter_per_solid_area, read_packing)
from .base import EngineOutputs, EngineProfile, make_environment, python_literal, read_json

MM = 1e-3
MPA = 1e6
INSTALL_HINT = "install it with: apt-get install -y yade (or run scripts/setup.sh)"

# Numerical controls of the decks: not physics, but recorded in every deck and its echo.
CONTROLS = {
    "timestep_safety": 0.5,
    "check_interval": 20,          # steps between settling checks while compacting
    "unbalanced_tol": 0.01,        # unbalanced force ratio taken as static equilibrium
    "relax_steps": 4000,           # cap on settling steps after each layer
    "compaction_step_fraction": 0.01,    # top wall moves at most this * area-weighted mean r per step
    "compaction_max_steps": 100000,      # cap on compaction steps per layer
    "compaction_stiffness_factor": 0.1,  # contact stiffness while compacting / true stiffness
    "compaction_dt_factor": 10.0,  # mass-scaled compaction timestep / finest disc's timestep
    "record_interval": 25,         # steps between curve records
    "scan_every_records": 8,       # bond-break scans every this many records
    "servo_interval": 2,           # steps between servo updates of the lateral walls
    "servo_gain": 0.5,
    "servo_max_step_fraction": 0.002,
    "sigma3_tolerance": 0.01,      # consolidation: relative stress tolerance
    "sigma3_abs_tolerance_Pa": 2000.0,
    "consolidation_max_steps": 60000,
    "min_strain_for_stop": 5e-4,   # no post-peak stop before this axial strain (noise at start)
    "min_peak_deviator_over_sigma3": 0.5,   # nor below this peak deviator (a confined failure's)
    # nor before the axial strain is this share past the peak's, the load still down: a local
    # break dips the load and an intact specimen regains it (a quick UCT stopped at 0.31 MPa
    # after 6 breaks, 0.22 of its 1.16 MPa peak; docs/methods.md)
    "post_peak_strain_window": 0.25,
    "seating_max_steps": 40000,
    "seating_checkpoint_steps": 2000,   # seating steps between checkpoints (a multiple of servo_interval)
    "gauge_fraction": 0.5,         # the strain gauge: discs in the central half of width and height
    "progress_records": 40,        # curve records between progress lines while loading
    "checkpoint_records": 800,     # curve records between test checkpoints (20,000 steps)
    "pbond_update_interval": 100,  # steps between parallel-bond updates (docs/parallel-bond.md)
}


class Yade:
    """The YADE engine (Debian package 2023.02a), run single-threaded with no reachable socket."""

    name = "yade"

    def profile(self) -> EngineProfile:
        return _profile()

    def argv(self, profile: EngineProfile, deck: str, threads: int = 1) -> list[str]:
        # A private network namespace: YADE's Python prompt and XMLRPC servers are unreachable.
        # OpenMP threads (-j) sum contact forces in a varying order: only -j1 is bit-reproducible.
        return ["unshare", "-rn", profile.executable, "-j", str(threads), "-n", "-x", deck]

    def default_threads(self, n_discs: int) -> int:
        return 1   # 2 threads gave only 1.24x at 48,000 discs, and lose bit-reproducibility

    def reproducibility(self, threads: int) -> str | None:
        # One thread: the decks resume from checkpoints exactly (each run continues from the
        # reloaded checkpoint, as a resume does: docs/architecture.md).
        if threads > 1:
            return (f"run on {threads} engine threads, which sum contact forces in a varying "
                    "order: a rerun or a resume gives other numbers")
        return None

    # ---- specimen stage -------------------------------------------------------------------
    def specimen_params(self, spec: SpecimenSpec, material: Material,
                        options: ModelOptions, loose: pd.DataFrame) -> dict:
        # The packing depends on no model option (``options`` is deliberately unused): compaction
        # is geometric (soft, frictionless, unbonded), so every effect acts in the test stage
        # alone and all of an effect's values share one cached packing.
        p = _material_params(spec, material, ModelOptions())
        p.update(
            width_m=spec.width_mm * MM,
            porosity=spec.porosity,
            compaction_stress_Pa=spec.compaction_stress_MPa * MPA,
            max_fill_height_m=float(loose["fill_height_mm"].max()) * MM,
            platen_friction_rad=0.0,   # compaction is frictionless (walls and grains)
            seating_stress_Pa=0.1 * spec.compaction_stress_MPa * MPA,
        )
        p.update({k: CONTROLS[k] for k in ("timestep_safety", "check_interval", "unbalanced_tol",
                                           "relax_steps", "compaction_step_fraction",
                                           "compaction_max_steps", "compaction_dt_factor",
                                           "compaction_stiffness_factor",
                                           "servo_gain", "servo_interval", "seating_max_steps",
                                           "seating_checkpoint_steps")})
        return p

    def specimen_inputs(self, spec: SpecimenSpec, material: Material, options: ModelOptions,
                        loose: pd.DataFrame) -> dict[str, str]:
        params = self.specimen_params(spec, material, options, loose)
        si = pd.DataFrame({"layer": loose["layer"], "class": loose["class"],
                           "x_m": loose["x_mm"] * MM, "y_m": loose["y_mm"] * MM,
                           "r_m": loose["r_mm"] * MM, "fill_height_m": loose["fill_height_mm"] * MM})
        return {"specimen.py": self._render("specimen.py.j2", "specimen.py",
                                            "layered filling and compaction", params),
                "loose.csv": si.to_csv(index=False, float_format="%.9e")}

    def expected_specimen_files(self) -> list[str]:
        return ["packing.csv", "packing.json", "echo.json"]

    def checkpoint_files(self) -> list[str]:
        return ["checkpoint.yade.gz"]   # the deck's own state is saved inside it

    def specimen_decks(self, inputs: dict[str, str]) -> list[tuple[str, list[str]]]:
        return [("specimen.py", self.expected_specimen_files())]   # one deck, its own checkpoints

    def read_packing(self, workdir: Path) -> tuple[pd.DataFrame, dict]:
        """The compacted packing in mm (the deck writes the engine-neutral file itself), and the
        compaction record."""
        return read_packing(workdir / PACKING_FILE), read_json(workdir / "packing.json")

    # ---- test stage -----------------------------------------------------------------------
    def test_params(self, run) -> dict:
        m, o, ld, sp = run.material, run.options, run.loading, run.specimen
        p = _material_params(sp, m, o)
        p.update(
            packing_csv="specimen/packing.csv",
            friction_rad=math.radians(m.friction_angle_deg),
            platen_friction_rad=math.radians(o.platen_friction_deg),
            contact_modulus_Pa=m.linear_contact_modulus_MPa * MPA,
            bond_modulus_Pa=m.bond_modulus_MPa * MPA,
            contact_kn_over_ks=m.contact_kn_over_ks,
            bond_kn_over_ks=m.bond_kn_over_ks,
            bond_tensile_Pa=m.bond_tensile_strength_MPa * MPA,
            bond_cohesion_Pa=m.bond_cohesion_MPa * MPA,
            bond_area_pfc2d=o.bond_area_law == "pfc2d",
            bond_gap_factor=o.bond_gap_factor,
            bond_model=o.bond_model,
            bond_moment_factor=o.bond_moment_factor,
            bond_radius_multiplier=o.bond_radius_multiplier,
            contact_release=o.contact_release,
            genesis_porosity=o.genesis_porosity,
            fine_stiffness_factor=o.fine_stiffness_factor,
            fine_bond_strength_factor=o.fine_bond_strength_factor,
            binder_dilution_factor=binder_dilution_factor(sp, o.binder_dilution_exponent),
            bond_strength_weibull_modulus=o.bond_strength_weibull_modulus,
            bond_strength_seed=sp.seed,
            porosity_change=o.porosity_change(sp.fine_fraction),
            sigma3_Pa=ld.sigma3_MPa * MPA,
            strain_rate_per_s=ld.strain_rate_per_s,
            post_peak_drop=ld.post_peak_drop,
            max_axial_strain=ld.max_axial_strain,
            snapshot_stresses_Pa=[s * MPA for s in ld.snapshot_stresses_MPa],
            vtk_every=int(ld.vtk_every),
            density_scaling=ld.density_scaling,
            fast_rate_factor=ld.fast_rate_factor,
            fast_rate_until_broken=ld.fast_rate_until_broken,
            grip_height_m=sp.coarse_diameter_mm[1] * MM,
        )
        p.update(CONTROLS)
        return p

    def test_inputs(self, run) -> dict[str, str]:
        deck = f"{run.loading.test}.py"
        return {deck: self._render(f"{run.loading.test}.py.j2", deck,
                                   f"{run.loading.test} test", self.test_params(run))}

    def expected_test_files(self) -> list[str]:
        return ["curve_raw.csv", "breaks_raw.csv", "particles.csv", "summary.json", "echo.json",
                "contacts_raw_bonded.csv", "contacts_raw_peak.csv", "contacts_raw_end.csv",
                *SNAPSHOT_FILES.values(), "bonds_raw.csv"]

    def read_bonds(self, workdir: Path) -> pd.DataFrame:
        """The bonds the deck installed, one row per bond: the pair, its area (mm^2) and the
        tensile strength and cohesion it was given (MPa), after every effect."""
        df = _read_csv(workdir / "bonds_raw.csv", "bonds_raw")
        return pd.DataFrame({"id1": df["id1"], "id2": df["id2"], "area_mm2": df["area_m2"] / MM**2,
                             "tensile_strength_MPa": df["tensile_strength_Pa"] / MPA,
                             "cohesion_MPa": df["cohesion_Pa"] / MPA})

    def read_outputs(self, workdir: Path) -> EngineOutputs:
        summary = read_json(workdir / "summary.json")
        contacts = {label: _read_csv(workdir / f"contacts_raw_{label}.csv", "contacts_raw")
                    for label in summary["snapshots"]}
        return EngineOutputs(particles=_read_csv(workdir / "particles.csv", "particles"),
                             curve=_read_csv(workdir / "curve_raw.csv", "curve_raw"),
                             breaks=_read_csv(workdir / "breaks_raw.csv", "breaks_raw"),
                             contacts=contacts, summary=summary,
                             snapshots={part: _read_csv(workdir / name, f"snapshot_{part}")
                                        for part, name in SNAPSHOT_FILES.items()})

    # ---- bond check: one parallel bond to failure, against its closed form ----------------
    BOND_CHECK_CASES = ("tension", "shear", "shear_compressed", "bending", "cantilever")

    def bond_check_inputs(self, case: str, material: Material, options: ModelOptions, *,
                          radius1_mm: float, radius2_mm: float, speed_m_s: float = 0.0,
                          spin_rad_s: float = 0.0, force_rate_N_s: float = 0.0,
                          compression_mm: float = 0.0, initial_overlap_mm: float = 0.0,
                          max_steps: int = 200000,
                          update_interval: int = CONTROLS["pbond_update_interval"]) -> dict[str, str]:
        """The deck ``bond_check.py``: discs of these radii bonded by the parallel bond of
        ``material`` and ``options`` (bond_model is taken as 'parallel'), loaded as ``case``."""
        from .. import validate
        validate.choice("case", case, self.BOND_CHECK_CASES)
        p = {"case": case, "radius1_m": validate.number("radius1_mm", radius1_mm, 0, 100, lo_open=True) * MM,
             "radius2_m": validate.number("radius2_mm", radius2_mm, 0, 100, lo_open=True) * MM,
             "initial_overlap_m": validate.number("initial_overlap_mm", initial_overlap_mm, 0, 1) * MM,
             "compression_m": validate.number("compression_mm", compression_mm, 0, 1) * MM,
             "speed_m_s": validate.number("speed_m_s", speed_m_s, 0, 10),
             "spin_rad_s": validate.number("spin_rad_s", spin_rad_s, 0, 1e3),
             "force_rate_N_s": validate.number("force_rate_N_s", force_rate_N_s, 0, 1e6),
             "max_steps": validate.number("max_steps", max_steps, 1, 1e7, integer=True),
             "thickness_m": material.thickness_mm * MM, "wall_half_thickness_m": 0.0,
             "density_kg_m3": material.density_kg_m3, "local_damping": material.local_damping,
             "friction_rad": math.radians(material.friction_angle_deg),
             "contact_modulus_Pa": material.linear_contact_modulus_MPa * MPA,
             "bond_modulus_Pa": material.bond_modulus_MPa * MPA,
             "contact_kn_over_ks": material.contact_kn_over_ks,
             "bond_kn_over_ks": material.bond_kn_over_ks,
             "bond_tensile_Pa": material.bond_tensile_strength_MPa * MPA,
             "bond_cohesion_Pa": material.bond_cohesion_MPa * MPA,
             "bond_moment_factor": options.bond_moment_factor,
             "bond_radius_multiplier": options.bond_radius_multiplier,
             "contact_release": options.contact_release,
             "rolling_resistance": False, "rolling_stiffness": 0.0, "rolling_strength": 0.0,
             "timestep_safety": CONTROLS["timestep_safety"],
             "pbond_update_interval": validate.number("update_interval", update_interval, 1,
                                                      1e6, integer=True)}
        return {"bond_check.py": self._render("bond_check.py.j2", "bond_check.py",
                                              f"parallel bond check: {case}", p)}

    def _render(self, template: str, deck_name: str, title: str, params: dict) -> str:
        from .. import __version__
        return _environment().get_template(template).render(
            params=params, deck_name=deck_name, title=title, rfca_version=__version__)


def binder_dilution_factor(spec: SpecimenSpec, exponent: float) -> float:
    """(S_ref / S(H))^n: S the disc perimeter per solid area of ``spec`` from its size classes
    (specimen.perimeter_per_solid_area), S_ref that of the same classes at the reference H; exactly
    1 at the reference H or for n = 0."""
    if exponent == 0 or spec.fine_fraction == REFERENCE_FINE_FRACTION:
        return 1.0
    s_ref = perimeter_per_solid_area(replace(spec, fine_fraction=REFERENCE_FINE_FRACTION))
    return (s_ref / perimeter_per_solid_area(spec)) ** exponent


def _material_params(spec: SpecimenSpec, m: Material, o: ModelOptions) -> dict:
    """Per-class Young's moduli and the shared grain and damping parameters, SI."""
    t = m.thickness_mm * MM
    r_fine = sum(spec.fine_diameter_mm) / 4.0 * MM
    r_coarse = sum(spec.coarse_diameter_mm) / 4.0 * MM
    e_contact = m.linear_contact_modulus_MPa * MPA
    return {
        "thickness_m": t,
        "young_fine_Pa": e_contact * t / r_fine * o.fine_stiffness_factor,
        "young_coarse_Pa": e_contact * t / r_coarse,
        "ks_over_kn": 1.0 / m.contact_kn_over_ks,
        "density_kg_m3": m.density_kg_m3,
        "local_damping": m.local_damping,
        "rolling_resistance": o.rolling_resistance,
        "rolling_stiffness": o.rolling_stiffness,
        "rolling_strength": o.rolling_strength,
        "wall_half_thickness_m": spec.coarse_diameter_mm[1] * MM,
    }


@functools.lru_cache(maxsize=1)
def _environment():
    return make_environment("yade", python_literal)


@functools.lru_cache(maxsize=1)
def _profile() -> EngineProfile:
    exe = shutil.which("yade")
    if exe is None:
        raise EngineNotFound(f"YADE is not installed (no 'yade' on PATH); {INSTALL_HINT}")
    if shutil.which("unshare") is None:
        raise EngineNotFound("'unshare' (util-linux) is needed to run YADE without reachable "
                             "network servers; install it with: apt-get install -y util-linux")
    out = subprocess.run(["unshare", "-rn", exe, "--version"], capture_output=True, text=True,
                         timeout=120)
    match = re.search(r"Yade version:\s*(\S+)", out.stdout + out.stderr)
    if out.returncode != 0 or not match:
        raise EngineNotFound(f"'{exe} --version' failed (exit {out.returncode}): "
                             f"{(out.stdout + out.stderr)[-300:]}; {INSTALL_HINT}")
    return EngineProfile(name="yade", executable=exe, version=match.group(1))


# The columns the readers need from each table the decks write (their headers).
OUTPUT_COLUMNS = {
    "particles": ("id", "class", "x_m", "y_m", "r_m"),
    "curve_raw": ("iter", "time_s", "axial_strain", "lateral_strain", "gauge_axial_strain",
                  "gauge_lateral_strain", "sigma_axial_Pa", "sigma_lateral_Pa", "unbalanced_force",
                  "inertial_number"),
    "breaks_raw": ("id1", "id2", "mode", "iter", "time_s", "axial_strain", "x_m", "y_m"),
    "contacts_raw": ("id1", "id2", "r1_m", "r2_m", "x_m", "y_m", "fn_N", "bonded"),
    "snapshot_index": ("label", "iter", "time_s", "axial_strain"),
    "snapshot_discs": ("iter", "id", "x_m", "y_m", "vx_m_s", "vy_m_s", "wz_rad_s"),
    "snapshot_contacts": ("iter", "id1", "id2", "fn_N", "fs_N", "bonded"),
    "bonds_raw": ("id1", "id2", "area_m2", "tensile_strength_Pa", "cohesion_Pa"),
}
# The VTK snapshot tables of the test decks (write_vtk_raw), by EngineOutputs.snapshots key.
SNAPSHOT_FILES = {"index": "snapshots_raw.csv", "discs": "snapshot_discs_raw.csv.gz",
                  "contacts": "snapshot_contacts_raw.csv.gz"}


def _read_csv(path: Path, table: str) -> pd.DataFrame:
    """One of the decks' tables, with the columns OUTPUT_COLUMNS[table] checked."""
    if not path.exists():
        raise ParseError(f"{path} is missing: the deck did not write it")
    try:
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, OSError, EOFError) as exc:   # gz too
        raise ParseError(f"{path} is malformed: {exc}") from exc
    missing = [c for c in OUTPUT_COLUMNS[table] if c not in df.columns]
    if missing:
        raise ParseError(f"{path} lacks the columns {', '.join(missing)}: it was not written by "
                         "this rfca's deck (rerun the run into a new directory)")
    return df


