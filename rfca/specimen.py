"""Numerical specimens: Eq. 2-3 particle counts, profiles, the layered loose fill and packing checks.

Everything here is pure (numbers in, arrays out); the engine only compacts what this module fills.
Lengths are in mm at the interface and inside the arrays; decks receive SI values.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from . import validate
from .errors import InputError, ParseError

FINE, COARSE = 0, 1
# The engines that build packings (rfca/engines); the packing they leave is engine-neutral.
PACKERS = ("yade", "liggghts")
PACKING_FILE = "packing.csv"   # id, class, x_m, y_m, r_m: what every test deck reads
# The fine fraction at which the H-dependent effects (binder dilution, density by H) are neutral:
# the paper's calibration point (rfca/effects.py).
REFERENCE_FINE_FRACTION = 0.3


@dataclass(frozen=True)
class SpecimenSpec:
    """What a numerical specimen depends on; its hash names the cached packing."""

    fine_fraction: float
    width_mm: float = 50.0
    height_mm: float = 100.0
    porosity: float = 0.072
    fine_diameter_mm: tuple[float, float] = (0.24, 0.27)
    coarse_diameter_mm: tuple[float, float] = (1.8, 2.7)
    n_layers: int = 8
    fill_area_fraction: float = 0.4
    compaction_stress_MPa: float = 0.5
    seed: int = 1
    packer: str = "yade"   # the engine that fills and compacts it

    def __post_init__(self) -> None:
        validate.number("fine_fraction", self.fine_fraction, 0, 1, lo_open=True, hi_open=True)
        validate.number("width_mm", self.width_mm, 1, 1000, unit="mm")
        validate.number("height_mm", self.height_mm, 1, 2000, unit="mm")
        validate.number("porosity", self.porosity, 0.01, 0.6)
        for name, (lo, hi) in (("fine_diameter_mm", self.fine_diameter_mm),
                               ("coarse_diameter_mm", self.coarse_diameter_mm)):
            validate.number(f"{name}[0]", lo, 0.001, 50, unit="mm")
            validate.number(f"{name}[1]", hi, lo, 50, unit="mm")
        if self.fine_diameter_mm[1] >= self.coarse_diameter_mm[0]:
            raise InputError("fine_diameter_mm", self.fine_diameter_mm,
                             f"a range below coarse_diameter_mm[0] = {self.coarse_diameter_mm[0]} mm")
        validate.number("n_layers", self.n_layers, 1, 100, integer=True)
        if self.coarse_diameter_mm[1] > min(self.width_mm, self.height_mm / self.n_layers):
            raise InputError("coarse_diameter_mm", self.coarse_diameter_mm,
                             "a maximum below the width and the layer height of the specimen")
        validate.number("fill_area_fraction", self.fill_area_fraction, 0.05, 0.45)
        validate.number("compaction_stress_MPa", self.compaction_stress_MPa, 0.001, 10, unit="MPa")
        validate.number("seed", self.seed, 0, 2**31 - 1, integer=True)
        validate.choice("packer", self.packer, PACKERS)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Profile:
    """A named scaling of the paper's specimen; ``scales`` says exactly what differs from the paper."""

    name: str
    width_mm: float
    height_mm: float
    fine_diameter_factor: float
    porosity: float
    n_layers: int
    scales: str
    packer: str = "yade"   # the default packing engine, chosen from measurements (README)

    def specimen(self, fine_fraction: float, seed: int = 1, **overrides) -> SpecimenSpec:
        fine = tuple(round(d * self.fine_diameter_factor, 6) for d in PAPER_FINE_DIAMETER_MM)
        base = SpecimenSpec(fine_fraction=fine_fraction, width_mm=self.width_mm,
                            height_mm=self.height_mm, porosity=self.porosity,
                            fine_diameter_mm=fine, n_layers=self.n_layers, seed=seed,
                            packer=self.packer)
        return replace(base, **overrides) if overrides else base


PAPER_FINE_DIAMETER_MM = (0.24, 0.27)  # Table 3 (the text's 0.12-0.15 mm is inconsistent with Table 2)

PROFILES: dict[str, Profile] = {
    p.name: p for p in (
        Profile("tiny", 12.0, 24.0, 3.0, 0.16, 4,
                "specimen 12 x 24 mm (paper 50 x 100), fine diameters x3 (0.72-0.81 mm), "
                "porosity 0.16 (reachable without overlap at that size ratio), 4 layers; "
                "coarse sizes as the paper. A few hundred discs: for tests."),
        Profile("quick", 16.0, 32.0, 3.0, 0.16, 8,
                "specimen 16 x 32 mm (0.32 x the paper's), fine diameters x3 (0.72-0.81 mm), "
                "porosity 0.16; coarse sizes and 8 layers as the paper. 190-690 discs."),
        Profile("study", 25.0, 50.0, 3.0, 0.072, 8,
                "specimen 25 x 50 mm (half the paper's), fine diameters x3 (0.72-0.81 mm), "
                "Eq. 2-3 counts at the paper's porosity 0.072 (the packing jams at 0.14-0.16 and "
                "stands about 10% taller), 8 layers, packed by LIGGGHTS as the paper's; "
                "coarse sizes as the paper. 510-1,860 discs: the paper's matrix with 3 seeds on "
                "a workstation (docs/validation/scale-study.md).",
                packer="liggghts"),
        Profile("paper", 50.0, 100.0, 1.0, 0.072, 8,
                "the paper's geometry: 50 x 100 mm, Table 3 sizes, porosity 0.072 implied by "
                "Table 2's counts, 8 layers. 10,000-64,000 discs; packed by LIGGGHTS "
                "(H = 0.7 in 17 min on 2 cores, against about 7.5 h with YADE).",
                packer="liggghts"),
    )
}


def profile(name: str) -> Profile:
    """Look up a profile by name with an error that lists the choices."""
    validate.choice("profile", name, PROFILES)
    return PROFILES[name]


def compaction_eta_s(elapsed_s: float, layers_done: int, layers: int, first: int = 0) -> float:
    """Seconds left in a layered compaction that has compacted layers first+1 .. layers_done in
    ``elapsed_s``: a layer costs in proportion to the discs already in the box, so layer k costs
    about k units (equal layers, similar steps per layer)."""
    def units(n: int) -> float:
        return n * (n + 1) / 2
    done = units(layers_done) - units(first)
    return elapsed_s * (units(layers) - units(layers_done)) / done if done > 0 else math.nan


def particle_counts(spec: SpecimenSpec) -> tuple[int, int]:
    """(N_fine, N_coarse) by the paper's Eq. 2-3, 2D area fractions, rounded to the nearest disc."""
    solid = spec.width_mm * spec.height_mm * (1.0 - spec.porosity)
    area_fine, area_coarse = solid * spec.fine_fraction, solid * (1.0 - spec.fine_fraction)
    r_fine = sum(spec.fine_diameter_mm) / 2.0  # r_min + r_max
    r_coarse = sum(spec.coarse_diameter_mm) / 2.0
    n_fine = 4.0 * area_fine / (math.pi * r_fine**2)
    n_coarse = 4.0 * area_coarse / (math.pi * r_coarse**2)
    return int(round(n_fine)), int(round(n_coarse))


def loose_layers(spec: SpecimenSpec) -> pd.DataFrame:
    """Random non-overlapping discs for each layer, in its own fill box of width x fill height.

    Columns: layer, class (0 fine, 1 coarse), x_mm, y_mm, r_mm, with y measured from the layer's
    base. Radii are uniform by count within each class; coarse discs are placed first.
    """
    rng = np.random.default_rng(spec.seed)
    n_fine, n_coarse = particle_counts(spec)
    fine_per_layer = np.diff(np.linspace(0, n_fine, spec.n_layers + 1).round().astype(int))
    coarse_per_layer = np.diff(np.linspace(0, n_coarse, spec.n_layers + 1).round().astype(int))
    frames = []
    for layer, (nf, nc) in enumerate(zip(fine_per_layer, coarse_per_layer)):
        r_c = rng.uniform(*spec.coarse_diameter_mm, size=nc) / 2.0
        r_f = rng.uniform(*spec.fine_diameter_mm, size=nf) / 2.0
        radii = np.concatenate([np.sort(r_c)[::-1], r_f])
        classes = np.concatenate([np.full(nc, COARSE), np.full(nf, FINE)])
        fill_height = max(np.pi * np.sum(radii**2) / (spec.width_mm * spec.fill_area_fraction),
                          2.2 * spec.coarse_diameter_mm[1])
        xy = _random_sequential_fill(radii, spec.width_mm, fill_height, rng)
        frames.append(pd.DataFrame({"layer": layer, "class": classes, "x_mm": xy[:, 0],
                                    "y_mm": xy[:, 1], "r_mm": radii,
                                    "fill_height_mm": fill_height}))
    return pd.concat(frames, ignore_index=True)


def _random_sequential_fill(radii: np.ndarray, width: float, height: float,
                            rng: np.random.Generator, max_tries: int = 20000) -> np.ndarray:
    """Place discs one by one at random points where they overlap neither walls nor each other."""
    cell = 2.0 * float(radii.max())
    reach = float(radii.max())
    grid: dict[tuple[int, int], list[int]] = {}
    xy = np.empty((len(radii), 2))
    big = radii > 2.0 * radii.min()
    fine_cell = 2.0 * float(radii.min())
    fine_reach = float(radii[~big].max()) if (~big).any() else 0.0
    fine_grid: dict[tuple[int, int], list[int]] = {}
    for i, r in enumerate(radii):
        for _ in range(max_tries):
            x = rng.uniform(r, width - r)
            y = rng.uniform(r, height - r)
            if not _overlaps(x, y, r, xy, radii, grid, cell, reach + r) and \
               not _overlaps(x, y, r, xy, radii, fine_grid, fine_cell, fine_reach + r):
                break
        else:
            raise InputError("fill_area_fraction", None,
                             "a smaller value: the loose fill box is too crowded to place discs")
        xy[i] = (x, y)
        target, size = (grid, cell) if big[i] else (fine_grid, fine_cell)
        target.setdefault((int(x // size), int(y // size)), []).append(i)
    return xy


def _overlaps(x: float, y: float, r: float, xy: np.ndarray, radii: np.ndarray,
              grid: dict, cell: float, reach: float) -> bool:
    span = int(math.ceil(reach / cell))
    cx, cy = int(x // cell), int(y // cell)
    for gx in range(cx - span, cx + span + 1):
        for gy in range(cy - span, cy + span + 1):
            for j in grid.get((gx, gy), ()):
                dx, dy = xy[j, 0] - x, xy[j, 1] - y
                rr = radii[j] + r
                if dx * dx + dy * dy < rr * rr:
                    return True
    return False


def write_packing(path: Path, packing: pd.DataFrame) -> None:
    """The engine-neutral packing file (SI) from a packing table in mm (id, class, x, y, r)."""
    pd.DataFrame({"id": packing["id"], "class": packing["class"], "x_m": packing["x_mm"] * 1e-3,
                  "y_m": packing["y_mm"] * 1e-3, "r_m": packing["r_mm"] * 1e-3}).to_csv(
        path, index=False, float_format="%.17g")


def read_packing(path: Path) -> pd.DataFrame:
    """A packing file (write_packing's or YADE's specimen deck's) as a table in mm."""
    if not path.exists():
        raise ParseError(f"{path} is missing: the specimen stage did not write it")
    try:
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, OSError) as exc:
        raise ParseError(f"{path} is malformed: {exc}") from exc
    missing = [c for c in ("id", "class", "x_m", "y_m", "r_m") if c not in df.columns]
    if missing:
        raise ParseError(f"{path} lacks the columns {', '.join(missing)}: rebuild the specimen")
    return pd.DataFrame({"id": df["id"], "class": df["class"], "x_mm": df["x_m"] * 1e3,
                         "y_mm": df["y_m"] * 1e3, "r_mm": df["r_m"] * 1e3})


def band_porosity(packing: pd.DataFrame, width_mm: float, height_mm: float,
                  n_bands: int) -> np.ndarray:
    """2D porosity of ``n_bands`` equal horizontal bands, with discs cut exactly at band edges."""
    edges = np.linspace(0.0, height_mm, n_bands + 1)
    y, r = packing["y_mm"].to_numpy(), packing["r_mm"].to_numpy()
    below = np.array([_disc_area_below(y, r, e).sum() for e in edges])
    return 1.0 - np.diff(below) / (width_mm * np.diff(edges))


def _disc_area_below(yc: np.ndarray, r: np.ndarray, level: float) -> np.ndarray:
    """Area of each disc below the horizontal line y = level (circular segment formula)."""
    h = np.clip(level - (yc - r), 0.0, 2.0 * r)
    d = r - h
    return r**2 * np.arccos(np.clip(d / r, -1.0, 1.0)) - d * np.sqrt(np.maximum(2 * r * h - h**2, 0))


def porosity(packing: pd.DataFrame, width_mm: float, height_mm: float) -> float:
    """2D porosity 1 - sum(pi r^2) / (w h); the engine's own porosity is volume-based."""
    return 1.0 - float(np.pi * np.sum(packing["r_mm"] ** 2)) / (width_mm * height_mm)


def overlap_stats(packing: pd.DataFrame) -> dict:
    """Overlap of touching discs relative to the smaller radius: mean, 99th percentile, max."""
    xy = packing[["x_mm", "y_mm"]].to_numpy()
    r = packing["r_mm"].to_numpy()
    pairs = cKDTree(xy).query_pairs(2.0 * float(r.max()), output_type="ndarray")
    if len(pairs) == 0:
        return {"overlap_mean_rel": 0.0, "overlap_p99_rel": 0.0, "overlap_max_rel": 0.0}
    dist = np.linalg.norm(xy[pairs[:, 0]] - xy[pairs[:, 1]], axis=1)
    overlap = r[pairs[:, 0]] + r[pairs[:, 1]] - dist
    rel = overlap[overlap > 0] / np.minimum(r[pairs[:, 0]], r[pairs[:, 1]])[overlap > 0]
    if len(rel) == 0:
        rel = np.zeros(1)
    return {"overlap_mean_rel": float(rel.mean()), "overlap_p99_rel": float(np.quantile(rel, 0.99)),
            "overlap_max_rel": float(rel.max())}


def summarize(packing: pd.DataFrame, spec: SpecimenSpec, height_mm: float) -> dict:
    """Achieved porosity, counts by class and per-layer porosity spread of a compacted packing."""
    bands = band_porosity(packing, spec.width_mm, height_mm, spec.n_layers)
    n_fine_target, n_coarse_target = particle_counts(spec)
    return {
        "n_particles": int(len(packing)),
        "n_fine": int((packing["class"] == FINE).sum()),
        "n_coarse": int((packing["class"] == COARSE).sum()),
        "n_fine_eq3": n_fine_target,
        "n_coarse_eq3": n_coarse_target,
        "porosity_target": spec.porosity,
        "porosity": porosity(packing, spec.width_mm, height_mm),
        "height_mm": height_mm,
        "layer_porosity": [float(b) for b in bands],
        "layer_porosity_spread": float(bands.max() - bands.min()),
        **overlap_stats(packing),
    }


def check_counts(summary: dict) -> None:
    """A packing holds exactly the discs the fill placed by Eq. 2-3: none lost, none added twice
    (as a resume from a checkpoint that disagrees with its layer log would)."""
    for name in ("fine", "coarse"):
        got, placed = summary[f"n_{name}"], summary[f"n_{name}_eq3"]
        if got != placed:
            raise ParseError(f"the packing holds {got} {name} discs but {placed} were placed: "
                             "rebuild the specimen into a new directory")


def perimeter_per_solid_area(spec: SpecimenSpec) -> float:
    """S (1/mm): the expected disc perimeter per solid area of the discs ``spec``'s fill places,
    from its size classes: Eq. 2-3 counts (N_class proportional to the class's solid area over
    its mean radius squared) and radii uniform by count within each class, so
    S = sum N 2 pi E[r] / sum N pi E[r^2]. It rises with H: fine discs bring more surface."""
    perimeter = area = 0.0
    for share, (d_lo, d_hi) in ((spec.fine_fraction, spec.fine_diameter_mm),
                                (1.0 - spec.fine_fraction, spec.coarse_diameter_mm)):
        a, b = d_lo / 2.0, d_hi / 2.0
        count = share / ((a + b) / 2.0) ** 2
        perimeter += count * 2.0 * math.pi * (a + b) / 2.0
        area += count * math.pi * (a * a + a * b + b * b) / 3.0
    return perimeter / area
