"""Everything rfca knows about LIGGGHTS (Debian's 3.8.0, MPI build): the packing stage's decks,
their launch and their outputs.

LIGGGHTS has no bonded-particle model (../shared/design/ENGINE_NOTES.md), so it only prepares
specimens: the layered filling and compaction of section 3.1, frictionless and unbonded, which is
what it steps fast. Each layer is its own deck and process: it reads the packing the layer below
left (``layer_<k-1>.data``, written by LIGGGHTS' write_data), adds its loose discs, compacts and
relaxes, and writes its own. A stopped build resumes from the last finished layer's files, and an
uninterrupted build takes the same path through them, so both give the same bytes. The last deck
seats the packing at the true stiffness and writes it (packing.dump), which rfca turns into the
engine-neutral packing the YADE test decks read.

Scaling, a documented choice: each class's discs share one mass, in proportion to the class's
mean radius (specimen_params says why), so one timestep serves all; the packing stage is
geometric and quasi-static, so masses set the path's time scale, not the jammed state it reaches.
"""
from __future__ import annotations

import functools
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import EngineNotFound, ParseError
from ..materials import Material, ModelOptions
from ..specimen import COARSE, FINE, SpecimenSpec
from .base import EngineProfile, make_environment, read_json

MM = 1e-3
MPA = 1e6
INSTALL_HINT = "install it with: apt-get install -y liggghts openmpi-bin iproute2 (or run scripts/setup.sh)"
TYPES = {FINE: 1, COARSE: 2}   # LIGGGHTS atom types; 3 is the walls
# The decks' stop codes (LIGGGHTS' print cannot substitute inside a quoted JSON string)
STOPS = {0: "step_cap", 1: "target_porosity", 2: "stress_cap"}
# Open MPI refuses to start as root without these (the CI machine runs as root)
ROOT_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}

# Numerical controls of the packing decks (recorded in every deck and its echo).
CONTROLS = {
    "check_interval": 100,            # steps between the servo's and the balance checks
    "unbalanced_tol": 0.01,           # net force / column force taken as static equilibrium
    "relax_steps": 4000,              # cap on settling steps after each layer
    "compaction_step_fraction": 0.01,     # top wall moves at most this * area-weighted mean r per step
    "compaction_max_steps": 100000,       # cap on compaction steps per layer
    "compaction_stiffness_factor": 0.1,   # contact stiffness while compacting / true stiffness
    "compaction_dt_factor": 10.0,     # the shared timestep / the finest disc's critical one
    "timestep_fraction": 0.2,         # dt = this * sqrt(mass / stiffest contact)
    "damping_ratio": 0.7,             # normal contact damping / critical
    "landing_steps": 200,             # the wall slows to land on the target height over these
    "servo_gain": 5.0,                # full speed at a 20% force error
    "seating_max_steps": 40000,
    "progress_intervals": 20,         # servo intervals between the seating's progress records
    "thermo_every": 1000,
}


class Liggghts:
    """LIGGGHTS-PUBLIC as a packing engine, launched through mpirun in a private network
    namespace (Open MPI and LIGGGHTS listen on 0.0.0.0 otherwise)."""

    name = "liggghts"

    def profile(self) -> EngineProfile:
        return _profile()

    def argv(self, profile: EngineProfile, deck: str, threads: int = 1) -> list[str]:
        # the namespace's loopback must be up for MPI_Init; "$0" "$@" keep the deck name data
        return ["unshare", "-rn", "sh", "-c", 'ip link set lo up && exec "$0" "$@"',
                shutil.which("mpirun") or "mpirun", "--allow-run-as-root", "--bind-to", "none",
                "-np", str(threads), profile.executable, "-in", deck, "-log", "none"]

    def default_threads(self, n_discs: int) -> int:
        """MPI ranks where they pay: 2 ranks gave 1.88x at 66,304 discs and were slower at 1,750
        (ENGINE_NOTES.md), so every core from 10,000 discs on, else one."""
        return (os.cpu_count() or 1) if n_discs >= 10_000 else 1

    def reproducibility(self, threads: int) -> str | None:
        if threads > 1:
            return (f"packed on {threads} MPI ranks: the domain decomposition orders the force "
                    "sums by rank, so another rank count gives other numbers")
        return None

    # ---- specimen stage -------------------------------------------------------------------
    def specimen_params(self, spec: SpecimenSpec, material: Material, options: ModelOptions,
                        loose: pd.DataFrame) -> dict:
        # like YADE's, the packing depends on no model option (``options`` unused)
        c = CONTROLS
        w = spec.width_mm * MM
        r = loose["r_mm"].to_numpy() * MM
        r_load = float(np.sum(r**3) / np.sum(r**2))   # area-weighted mean radius: carries the load
        # every contact kn = E t, as YADE's compaction has it (its per-class moduli E t / R give
        # 2 Ea Ra Eb Rb / (Ea Ra + Eb Rb) = E t for any pair); PFC2D's per-pair form is the bonds'
        kn = material.linear_contact_modulus_MPa * MPA * c["compaction_stiffness_factor"]
        r_min = float(r.min())
        # mass scaling per class, in proportion to the class's mean radius (the finest disc's
        # true mass times compaction_dt_factor^2 at the fine class): a disc's contacts grow with
        # its perimeter, so every disc's mass over its contacts' stiffness is about the same, as
        # YADE's per-body density scaling makes it. True densities left a coarse disc too heavy
        # to get out of the wall's way (it passed through); equal masses, too light for the fine
        # discs ringing it (the layers did not settle).
        r_fine, r_coarse = (sum(d) / 4.0 * MM for d in (spec.fine_diameter_mm, spec.coarse_diameter_mm))
        m_fine = material.density_kg_m3 * math.pi * r_min**2 * c["compaction_dt_factor"] ** 2
        m_coarse = m_fine * r_coarse / r_fine
        dt = c["timestep_fraction"] * math.sqrt(m_fine / kn)
        # critical damping 2 sqrt(k / m_eff) per unit effective mass, at the classes' mean masses
        m_eff = {"ff": m_fine / 2, "fc": m_fine * m_coarse / (m_fine + m_coarse),
                 "cc": m_coarse / 2, "fw": m_fine, "cw": m_coarse}
        p = {"kn": kn, "kt": kn / material.contact_kn_over_ks,
             **{f"gn_{pair}": c["damping_ratio"] * 2 * math.sqrt(kn / m) for pair, m in m_eff.items()}}
        # the wall's largest step: a fraction of the load-carrying radius (as YADE's), but of no
        # more than 3 finest radii, or a fast wall squeezes fine discs through itself against
        # the heavier coarse ones (paper H = 0.3: 1% of its 0.9 mm lost a disc from the box)
        max_step = c["compaction_step_fraction"] * min(r_load, 3.0 * r_min)
        fill = loose.groupby("layer")["fill_height_mm"].first().to_numpy() * MM
        margin = spec.coarse_diameter_mm[1] * MM
        p.update(
            width_m=w, half_width_m=w / 2, porosity=spec.porosity,
            compaction_stress_Pa=spec.compaction_stress_MPa * MPA,
            seating_stress_Pa=0.1 * spec.compaction_stress_MPa * MPA,
            mass_fine_kg=m_fine, mass_coarse_kg=m_coarse, dt_s=dt, max_step_m=max_step, max_velocity=max_step / dt,
            skin_m=max(3.0 * max_step, 0.3 * r_min), mean_diameter_m=2 * float(r.mean()),
            box_xlo=-margin, box_xhi=w + margin, box_ylo=-margin,
            box_yhi=float(fill.sum()) + 2 * margin, box_zlo=-1.5 * margin, box_zhi=1.5 * margin,
            max_chunks=c["compaction_max_steps"] // c["check_interval"],
            relax_chunks=c["relax_steps"] // c["check_interval"],
            seating_blocks=c["seating_max_steps"] // (c["check_interval"] * c["progress_intervals"]),
            seating_max_steps=c["seating_max_steps"],
            **{k: c[k] for k in ("check_interval", "unbalanced_tol", "landing_steps",
                                 "servo_gain", "thermo_every", "progress_intervals")})
        return p

    def specimen_inputs(self, spec: SpecimenSpec, material: Material, options: ModelOptions,
                        loose: pd.DataFrame) -> dict[str, str]:
        params = self.specimen_params(spec, material, options, loose)
        layers = sorted(loose["layer"].unique())
        margin = params["box_xhi"] - params["width_m"]   # the wall spans the box but its edges
        files = {"top.stl": _wall_stl(-margin / 2, params["width_m"] + margin / 2, margin)}
        solid = 0.0
        for k in layers:
            rows = loose[loose["layer"] == k]
            solid += float(np.pi * np.sum((rows["r_mm"].to_numpy() * MM) ** 2))
            files[f"loose_{k}.data"] = _data_file(rows, params)
            files[f"layer_{k}.in"] = self._render(
                "layer.in.j2", f"layer_{k}.in", f"layer {k + 1} of {len(layers)}", params,
                layer=int(k), layers=len(layers), first_id=int(rows.index[0]) + 1,
                last_id=int(rows.index[-1]) + 1,
                fill_height_m=float(rows["fill_height_mm"].iloc[0]) * MM, stiffness_scale=1.0,
                target_height_m=solid / ((1.0 - spec.porosity) * params["width_m"]))
        files["seat.in"] = self._render(
            "seat.in.j2", "seat.in", "seating", params, layers=len(layers),
            stiffness_scale=1.0 / CONTROLS["compaction_stiffness_factor"])
        return files

    def specimen_decks(self, inputs: dict[str, str]) -> list[tuple[str, list[str]]]:
        """The decks in order, each with the files that show it finished."""
        layers = sorted(int(n[len("layer_"):-len(".in")]) for n in inputs if n.startswith("layer_"))
        return [*((f"layer_{k}.in", [f"layer_{k}.data", f"layer_{k}.face", f"layer_{k}.json"])
                  for k in layers), ("seat.in", self.expected_specimen_files())]

    def expected_specimen_files(self) -> list[str]:
        return ["packing.dump", "seating.json", "echo.json"]

    def checkpoint_files(self) -> list[str]:
        return []   # no checkpoint inside a deck: the finished layers are the checkpoints

    def read_packing(self, workdir: Path) -> tuple[pd.DataFrame, dict]:
        """The seated packing in mm and the compaction record, as YADE's reader gives them."""
        df = _read_dump(workdir / "packing.dump")
        kind = {v: k for k, v in TYPES.items()}
        if not df["type"].isin(list(kind)).all():
            raise ParseError(f"{workdir / 'packing.dump'} holds atoms of a type other than 1 and 2")
        packing = pd.DataFrame({"id": df["id"] - 1, "class": df["type"].map(kind),
                                "x_mm": df["x"] / MM, "y_mm": df["y"] / MM,
                                "r_mm": df["radius"] / MM})
        seating = read_json(workdir / "seating.json")
        seating["seating_stop"] = STOPS[seating["seating_stop"]]
        layers = [read_json(workdir / f"layer_{k}.json")
                  for k in range(len(list(workdir.glob("layer_*.json"))))]
        for layer in layers:
            layer["stop"] = STOPS[layer["stop"]]
        info = dict(seating, layers=layers,
                    steps=int(sum(l["steps"] for l in layers) + seating["seating_steps"]),
                    checkpoint_wall_s=0.0)
        return packing, info

    # ---- no test stage: LIGGGHTS has no bonded-particle model -------------------------------
    def _render(self, template: str, deck_name: str, title: str, params: dict, **extra) -> str:
        from .. import __version__
        return _environment().get_template(template).render(
            params=params, deck_name=deck_name, title=title, rfca_version=__version__, **extra)


def _wall_stl(x_lo: float, x_hi: float, z_half: float) -> str:
    """A flat wall at y = 0 from x_lo to x_hi across z = +-z_half, in near-square triangles
    (long thin ones fail LIGGGHTS' neighbour-list assertion)."""
    n = max(1, math.ceil((x_hi - x_lo) / (2 * z_half)))
    xs = np.linspace(x_lo, x_hi, n + 1)
    lines = ["solid top"]
    for a, b in zip(xs[:-1], xs[1:]):
        for tri in (((a, -z_half), (b, -z_half), (b, z_half)), ((a, -z_half), (b, z_half), (a, z_half))):
            lines += [" facet normal 0 -1 0", "  outer loop",
                      *(f"   vertex {x!r} 0.0 {z!r}" for x, z in ((float(x), float(z)) for x, z in tri)),
                      "  endloop", " endfacet"]
    return "\n".join([*lines, "endsolid top", ""])


def _data_file(rows: pd.DataFrame, params: dict) -> str:
    """A layer's loose discs as a LIGGGHTS data file (id type diameter density x y z), y from
    the layer's base; ids are the rows' positions in the whole fill, from 1."""
    r = rows["r_mm"].to_numpy() * MM
    head = [f"LIGGGHTS data: loose discs of layer {int(rows['layer'].iloc[0])}", "",
            f"{len(rows)} atoms", "3 atom types", "",
            f"{params['box_xlo']!r} {params['box_xhi']!r} xlo xhi",
            f"{params['box_ylo']!r} {params['box_yhi']!r} ylo yhi",
            f"{params['box_zlo']!r} {params['box_zhi']!r} zlo zhi", "", "Atoms", ""]
    mass = {FINE: params["mass_fine_kg"], COARSE: params["mass_coarse_kg"]}
    body = [f"{i + 1} {TYPES[int(c)]} {2 * ri!r} {mass[int(c)] / (math.pi * ri**2)!r} {x * MM!r} "
            f"{y * MM!r} 0.0" for i, c, ri, x, y in zip(rows.index, rows["class"], r.tolist(),
                                                      rows["x_mm"].tolist(), rows["y_mm"].tolist())]
    return "\n".join([*head, *body, ""])


def _read_dump(path: Path) -> pd.DataFrame:
    """A LAMMPS text dump with one snapshot (ITEM: ATOMS id type radius x y)."""
    if not path.exists():
        raise ParseError(f"{path} is missing: the deck did not write it")
    lines = path.read_text().splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
    except StopIteration:
        raise ParseError(f"{path} has no 'ITEM: ATOMS' section: it was not written by this rfca's deck")
    columns = lines[start].split()[2:]
    if columns[:5] != ["id", "type", "radius", "x", "y"]:
        raise ParseError(f"{path} has the columns {columns}, not id type radius x y")
    try:
        data = np.array([[float(v) for v in line.split()] for line in lines[start + 1:] if line.strip()])
    except ValueError as exc:
        raise ParseError(f"{path} is malformed: {exc}") from exc
    if data.ndim != 2 or data.shape[1] != len(columns):
        raise ParseError(f"{path} is malformed: rows of another length than its {len(columns)} columns")
    df = pd.DataFrame(data, columns=columns)
    return df.astype({"id": int, "type": int})


def _quote(name: str) -> str:
    """LIGGGHTS has no string escapes: only plain names and words (no quote, $, #, & or line
    break, which would start a substitution, a comment or a continuation) may reach a deck."""
    if not re.fullmatch(r"[A-Za-z0-9_.,() +-]+", name):
        raise ValueError(f"{name!r} cannot be written into a LIGGGHTS deck safely")
    return name


@functools.lru_cache(maxsize=1)
def _environment():
    return make_environment("liggghts", _quote)


@functools.lru_cache(maxsize=1)
def _profile() -> EngineProfile:
    exe = shutil.which("liggghts")
    missing = [n for n in ("liggghts", "mpirun", "ip", "unshare") if shutil.which(n) is None]
    if exe is None or missing:
        raise EngineNotFound(f"LIGGGHTS cannot be run here (missing: {', '.join(missing)}); "
                             f"{INSTALL_HINT}")
    # even "-h" initialises MPI, which listens on 0.0.0.0: probe inside the namespace too
    out = subprocess.run(["unshare", "-rn", "sh", "-c", 'ip link set lo up && exec "$0" "$@"',
                          exe, "-log", "none", "-h"], capture_output=True, text=True, timeout=120,
                         stdin=subprocess.DEVNULL, env=dict(os.environ, **ROOT_ENV))
    match = re.search(r"LIGGGHTS-PUBLIC (\S+?),", out.stdout + out.stderr)
    if not match:
        raise EngineNotFound(f"'{exe} -h' did not print a LIGGGHTS version: "
                             f"{(out.stdout + out.stderr)[-300:]}; {INSTALL_HINT}")
    return EngineProfile(name="liggghts", executable=exe, version=match.group(1))
