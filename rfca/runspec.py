"""A run's full state point: specimen, material, model options, loading, engine; canonical and hashed."""
from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from . import validate
from .errors import InputError
from .materials import Material, ModelOptions
from .specimen import SpecimenSpec

TESTS = ("uct", "triaxial", "tension")
ENGINES = ("yade",)


@dataclass(frozen=True)
class LoadingSpec:
    """How the specimen is loaded and when the run stops (MPa, 1/s, strain as a fraction)."""

    test: str
    sigma3_MPa: float = 0.0
    strain_rate_per_s: float = 0.4
    post_peak_drop: float = 0.3        # stop once the load has fallen this fraction below its peak
    max_axial_strain: float = 0.05     # stop here in any case (ductile curves)
    snapshot_stresses_MPa: tuple[float, ...] = (0.5,)
    # VTK snapshots every this many loading steps besides the contact-table moments (0: none).
    # Part of the run hash: it changes no number (tested) but what the run directory holds, and
    # snapshots come only from running the engine again.
    vtk_every: int = 5000
    # Fewer steps per test (docs/methods.md, "Fewer steps, certified"): the loading timestep in
    # multiples of the true-mass one, each disc's inertia scaled to be stable at it (YADE's density
    # scaling; 1: true masses), and the platen's speed times fast_rate_factor until the share
    # fast_rate_until_broken of the bonds has broken (1: one rate throughout). Defaults keep the
    # tested behaviour; bench/quasi_static.py certifies a choice against a run at half the rate.
    density_scaling: float = 1.0
    fast_rate_factor: float = 1.0
    fast_rate_until_broken: float = 0.001

    def __post_init__(self) -> None:
        validate.choice("test", self.test, TESTS)
        validate.number("sigma3_MPa", self.sigma3_MPa, 0, 50, unit="MPa")
        if self.test != "triaxial" and self.sigma3_MPa != 0:
            raise InputError("sigma3_MPa", self.sigma3_MPa,
                                      f"0 for the {self.test} test (confinement needs --test triaxial)")
        validate.number("strain_rate_per_s", self.strain_rate_per_s, 1e-4, 100, unit="1/s")
        validate.number("post_peak_drop", self.post_peak_drop, 0.01, 0.95)
        validate.number("max_axial_strain", self.max_axial_strain, 1e-4, 0.5)
        for s in self.snapshot_stresses_MPa:
            validate.number("snapshot_stresses_MPa[]", s, 0, 1000, lo_open=True, unit="MPa")
        validate.number("vtk_every", self.vtk_every, 0, 10**9, integer=True, unit="steps")
        validate.number("density_scaling", self.density_scaling, 1, 1000)
        validate.number("fast_rate_factor", self.fast_rate_factor, 1, 100)
        validate.number("fast_rate_until_broken", self.fast_rate_until_broken, 1e-4, 0.5)


@dataclass(frozen=True)
class RunSpec:
    """Everything that determines a run's numbers; its hash names the run directory."""

    specimen: SpecimenSpec
    loading: LoadingSpec
    material: Material = field(default_factory=Material)
    options: ModelOptions = field(default_factory=ModelOptions)
    engine: str = "yade"
    engine_version: str = ""
    timeout_s: float = 3600.0
    # engine threads of the test stage (YADE's OpenMP): faster on paper-size specimens, but
    # more than one sums contact forces in a varying order, so a rerun gives other numbers
    # (recorded in result.json); like the timeout, not part of the run's identity
    test_threads: int = 1
    # the campaign's replicate seed when the specimen's own seed is drawn from it (a campaign's
    # `specimens = "per_run"`: every run on its own packing); None: the specimen's seed is it
    replicate: int | None = None

    def __post_init__(self) -> None:
        validate.choice("engine", self.engine, ENGINES)
        validate.number("timeout_s", self.timeout_s, *validate.TIMEOUT_S, unit="s")
        validate.number("test_threads", self.test_threads, 1, os.cpu_count() or 1, integer=True)
        if self.replicate is not None:
            validate.number("seed", self.replicate, 0, 2**31 - 1, integer=True)

    @property
    def seed(self) -> int:
        """The replicate this run belongs to: what tables, fits and diagnoses group seeds by."""
        return self.specimen.seed if self.replicate is None else self.replicate

    def to_dict(self) -> dict:
        return asdict(self)

    def state_point(self) -> dict:
        """The canonical parameters that define the result (timeout and test threads excluded:
        they do not, beyond the threads' summation order), with
        the digest of the engines' decks and the code around them (deck_digest; the packer's
        too when another engine builds the specimen)."""
        d = self.to_dict()
        d.pop("timeout_s")
        d.pop("test_threads")
        if d["replicate"] is None:   # a shared packing's runs keep the identities they had
            d.pop("replicate")
        d["deck_digest"] = deck_digest(self.engine)
        if self.specimen.packer != self.engine:   # the packing stage's decks are part of it too
            d["packer_digest"] = deck_digest(self.specimen.packer)
        return d

    def run_hash(self) -> str:
        # kept on the instance beside the deck digests it was made with (a digest changes when
        # the deck code does): a diagnosis or a campaign asks the same spec for it many times,
        # and the canonical JSON of the whole state point is most of a plan's cost
        digests = (deck_digest(self.engine), deck_digest(self.specimen.packer))
        known = self.__dict__.get("_run_hash")
        if known is None or known[0] != digests:
            known = (digests, state_hash(self.state_point()))
            object.__setattr__(self, "_run_hash", known)   # not a field: equality, asdict ignore it
        return known[1]

    @classmethod
    def from_dict(cls, d: dict) -> "RunSpec":
        sp = dict(d["specimen"])
        sp["fine_diameter_mm"] = tuple(sp["fine_diameter_mm"])
        sp["coarse_diameter_mm"] = tuple(sp["coarse_diameter_mm"])
        ld = dict(d["loading"])
        ld["snapshot_stresses_MPa"] = tuple(ld["snapshot_stresses_MPa"])
        return cls(specimen=SpecimenSpec(**sp), loading=LoadingSpec(**ld),
                   material=Material(**d["material"]), options=ModelOptions(**d["options"]),
                   engine=d["engine"], engine_version=d.get("engine_version", ""),
                   timeout_s=d.get("timeout_s", 3600.0), test_threads=d.get("test_threads", 1),
                   replicate=d.get("replicate"))


# The code besides the templates that decides what an engine computes and what is read back:
# the specimen fill, the shared renderer, the engine's own module (mapping, controls, readers),
# the output tables, the curve and genesis measures in result.json and the VTK snapshots.
DECK_CODE = ("specimen.py", "engines/base.py", "engines/{engine}.py", "outputs.py",
             "analysis/curves.py", "analysis/contacts.py", "vtk.py")


@functools.lru_cache(maxsize=None)
def deck_digest(engine: str) -> str:
    """A digest of ``engine``'s deck templates and of the code that fills them in and reads their
    outputs (DECK_CODE): any change there gives new run and specimen identities, so a campaign
    never reuses a run that other code made or read."""
    from .engines.base import TEMPLATES
    package = Path(__file__).resolve().parent
    files = [*sorted((TEMPLATES / engine).glob("*.j2")),
             *(package / name.format(engine=engine) for name in DECK_CODE)]
    h = hashlib.sha256()
    for path in files:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def canonical_json(d: dict) -> str:
    return json.dumps(d, sort_keys=True, separators=(",", ":"))


def state_hash(d: dict) -> str:
    return hashlib.sha256(canonical_json(d).encode()).hexdigest()[:16]
