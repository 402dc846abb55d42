"""Campaign files (TOML): schema, whole-file validation with file/key/allowed-value messages, and
expansion into run specs, one per (H, sigma3, test, seed)."""
from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from . import measured, specimen, validate
from .errors import InputError
from .materials import Material, ModelOptions
from .runspec import ENGINES, TESTS, LoadingSpec, RunSpec
from .specimen import SpecimenSpec

AFTER_STEPS = ("fit", "report")
SPECIMEN_SHARING = ("shared", "per_run")
CAMPAIGN_KEYS = {
    "name": "a name for the campaign",
    "engine": f"one of {', '.join(ENGINES)}",
    "profile": f"one of {', '.join(specimen.PROFILES)}",
    "tests": f"a list of {', '.join(TESTS)}",
    "fine_fractions": "a list of numbers in (0, 1)",
    "sigma3_MPa": "a list of numbers >= 0 (confining stresses of triaxial tests)",
    "seeds": "a list of integers >= 0 (replicate specimens)",
    "specimens": "one of shared (the default: every test at one H and seed on one packing, so "
                 "their rows correlate) or per_run (every run on its own packing, as a laboratory "
                 "tests each specimen once; its seed drawn from the replicate seed, the test and "
                 "sigma3 by rfca.campaign.own_specimen_seed)",
    "timeout_s": "a number of seconds, per engine stage",
    "retries": "an integer in [0, 5]: extra attempts of a failed run",
    "test_threads": "an integer from 1 to this machine's cores: engine threads per test (YADE's "
                    "OpenMP; more than 1 is faster on paper-size specimens but not "
                    "bit-reproducible; workers x test_threads should not exceed the cores)",
    "after": f"a list of {', '.join(AFTER_STEPS)}",
    "fit_bootstrap": "an integer in [0, 100000]: resamples of the seeds for 95% intervals and "
                     "bands of the fits (rfca fit --bootstrap; 0: none; needs 3 or more seeds)",
    "lab_grain_densities_g_cm3": "[fine, coarse] grain densities converting a laboratory "
                                 "table's H (mass fraction) to the DEM's H (default "
                                 f"[{measured.Conversion().rho_fine_g_cm3}, "
                                 f"{measured.Conversion().rho_coarse_g_cm3}]: rfca.mixture)",
    "lab_data": "a path, relative to the campaign file, to measured data (rfca.measured: a "
                "laboratory table with columns H, ucs_MPa, E_MPa or the long format) shown "
                "against the simulation in the report",
}
SECTION_TYPES = {"specimen": SpecimenSpec, "material": Material, "options": ModelOptions,
                 "loading": LoadingSpec}
NOT_SETTABLE = {"specimen": {"fine_fraction", "seed"}, "loading": {"test", "sigma3_MPa"}}


@dataclass(frozen=True)
class Campaign:
    name: str
    engine: str
    profile: str
    tests: tuple[str, ...]
    fine_fractions: tuple[float, ...]
    sigma3_MPa: tuple[float, ...]
    seeds: tuple[int, ...]
    timeout_s: float
    retries: int
    after: tuple[str, ...]
    specimen: dict
    material: Material
    options: ModelOptions
    loading: dict
    source: str = ""
    lab_data: Path | None = None
    lab_conversion: measured.Conversion = measured.Conversion()
    test_threads: int = 1
    fit_bootstrap: int = 0
    # [loading.<test>]: keys of [loading] set for one test only (a setting certified for some tests)
    loading_by_test: dict[str, dict] = field(default_factory=dict)
    specimens: str = "shared"   # one of SPECIMEN_SHARING

    def run_specs(self, engine_version: str = "") -> list[RunSpec]:
        """Every run of the campaign, in a stable order."""
        return [self.run_spec(test, h, s3, seed, engine_version)
                for h in self.fine_fractions for seed in self.seeds for test in self.tests
                for s3 in (self.sigma3_MPa if test == "triaxial" else (0.0,))]

    def run_spec(self, test: str, fine_fraction: float, sigma3_MPa: float, seed: int,
                 engine_version: str = "") -> RunSpec:
        """The run of this campaign's specimen, material, options and loading at one condition."""
        own = self.specimens == "per_run"
        spec = specimen.profile(self.profile).specimen(
            fine_fraction, seed=own_specimen_seed(seed, test, sigma3_MPa) if own else seed,
            **self.specimen)
        loading = LoadingSpec(test=test, sigma3_MPa=sigma3_MPa,
                              **{**self.loading, **self.loading_by_test.get(test, {})})
        return RunSpec(specimen=spec, loading=loading, material=self.material,
                       options=self.options, engine=self.engine, engine_version=engine_version,
                       timeout_s=self.timeout_s, test_threads=self.test_threads,
                       replicate=seed if own else None)

    def with_values(self, values: dict[str, float]) -> "Campaign":
        """This campaign with [material] and [options] keys (by their TOML names) set to
        ``values``, each checked by its section's own validation."""
        sections = {"material": self.material.to_dict(), "options": self.options.to_dict()}
        for name, value in values.items():
            sections[numeric_parameter(name)][name] = value
        return replace(self, material=Material(**sections["material"]),
                       options=ModelOptions(**sections["options"]))


def own_specimen_seed(seed: int, test: str, sigma3_MPa: float) -> int:
    """The packing seed of one run of replicate ``seed`` when every run has its own specimen:
    NumPy's SeedSequence of (seed, the test's index in TESTS, sigma3 in Pa), 31 bits. Stable
    across campaigns, so the same condition and replicate reuse one cached packing."""
    entropy = [seed, TESTS.index(test), round(sigma3_MPa * 1e6)]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0] >> 1)


def numeric_parameter(name: str) -> str:
    """The section ([material] or [options]) of a numeric model parameter named as in TOML."""
    for section, cls in (("material", Material), ("options", ModelOptions)):
        for f in fields(cls):
            if f.name == name and f.type in ("float", float):
                return section
    allowed = [f.name for cls in (Material, ModelOptions) for f in fields(cls)
               if f.type in ("float", float)]
    raise InputError("parameter", name, "a numeric key of [material] or [options]: "
                     + ", ".join(allowed))


def measured_campaign_toml(base: Campaign, data: "measured.Measured", seeds: tuple[int, ...],
                           sections: dict[str, dict], name: str, measured_name: str,
                           header: str) -> str:
    """The TOML of ``base`` with ``sections``' keys set ({"material": {...}, "options": {...}}),
    run at every condition of ``data`` on ``seeds``, with ``measured_name`` as its lab data (what
    calibration and diagnosis write for `rfca campaign`)."""
    import tomli_w
    toml = tomllib.loads(base.source)
    # the TOML is the file the campaign was read from: a Campaign changed in code since (say by
    # dataclasses.replace) would be written stale, so its model is checked against its source
    model = ("specimen", "material", "options", "loading", "loading_by_test", "specimens")
    read = None if "campaign" not in toml else parse(
        {**toml, "campaign": {k: v for k, v in toml["campaign"].items() if k != "lab_data"}},
        source=base.source)
    if read is None or any(getattr(read, f) != getattr(base, f) for f in model):
        raise ValueError(f"campaign {base.name!r} differs from the TOML it was read from; build "
                         "it from TOML (campaign.parse) to write its calibrated or diagnosed file")
    for section, values in sections.items():
        toml.setdefault(section, {}).update(values)
    c = toml["campaign"]
    conditions = data.conditions()
    c["name"] = name
    c["tests"] = [t for t in TESTS if t in {x[0] for x in conditions}]
    c["fine_fractions"] = sorted({x[1] for x in conditions})
    if "triaxial" in c["tests"]:
        c["sigma3_MPa"] = sorted({x[2] for x in conditions if x[0] == "triaxial"})
    c["seeds"] = list(seeds)
    c["lab_data"] = measured_name
    if data.conversion is not None:
        c["lab_grain_densities_g_cm3"] = [data.conversion.rho_fine_g_cm3,
                                          data.conversion.rho_coarse_g_cm3]
    return header + tomli_w.dumps(toml)


def load(path: Path) -> Campaign:
    """Read and validate a campaign file as a whole, before any run starts."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError("campaign file", str(path), "an existing TOML file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError("TOML syntax", str(exc), "a valid TOML file", str(path)) from None
    return parse(data, where=str(path), source=text, base=path.parent)


def parse(data: dict, where: str = "campaign", source: str = "", base: Path = Path(".")) -> Campaign:
    allowed_sections = ("campaign", *SECTION_TYPES)
    for section in data:
        if section not in allowed_sections:
            raise InputError(f"[{section}]", "section", "one of " + ", ".join(
                f"[{s}]" for s in allowed_sections), where)
    if "campaign" not in data:
        raise InputError("[campaign]", "missing", "a [campaign] section", where)
    c = data["campaign"]
    for key in c:
        if key not in CAMPAIGN_KEYS:
            raise InputError(f"campaign.{key}", c[key], "one of the keys " + ", ".join(CAMPAIGN_KEYS),
                             where)
    for key in ("engine", "profile", "tests", "fine_fractions", "seeds"):
        if key not in c:
            raise InputError(f"campaign.{key}", "missing", CAMPAIGN_KEYS[key], where)

    def key(name: str) -> str:
        return f"campaign.{name}"

    name = c.get("name", Path(where).stem)
    if not isinstance(name, str):
        raise InputError(key("name"), name, "a string", where)
    engine = validate.choice(key("engine"), c["engine"], ENGINES, where)
    profile = validate.choice(key("profile"), c["profile"], specimen.PROFILES, where)
    tests = tuple(validate.choice(key("tests") + "[]", t, TESTS, where)
                  for t in _unique_list(key("tests"), c["tests"], where))
    h_list = tuple(validate.number(key("fine_fractions") + "[]", h, 0, 1, lo_open=True,
                                   hi_open=True, where=where)
                   for h in _unique_list(key("fine_fractions"), c["fine_fractions"], where))
    s3_list = tuple(validate.number(key("sigma3_MPa") + "[]", s, 0, 50, unit="MPa", where=where)
                    for s in _unique_list(key("sigma3_MPa"), c.get("sigma3_MPa", [0.0]), where))
    if "triaxial" in tests and "sigma3_MPa" not in c:
        raise InputError(key("sigma3_MPa"), "missing", "the confining stresses of the triaxial "
                         "tests, e.g. [0.0, 0.2, 0.4]", where)
    seeds = tuple(validate.number(key("seeds") + "[]", s, 0, 2**31 - 1, integer=True, where=where)
                  for s in _unique_list(key("seeds"), c["seeds"], where))
    timeout = validate.number(key("timeout_s"), c.get("timeout_s", 3600.0), 1, 7 * 86400,
                              unit="s", where=where)
    retries = validate.number(key("retries"), c.get("retries", 1), 0, 5, integer=True, where=where)
    threads = validate.number(key("test_threads"), c.get("test_threads", 1), 1,
                              os.cpu_count() or 1, integer=True, where=where)
    fit_bootstrap = validate.number(key("fit_bootstrap"), c.get("fit_bootstrap", 0), 0, 100_000,
                                    integer=True, where=where)
    sharing = validate.choice(key("specimens"), c.get("specimens", "shared"), SPECIMEN_SHARING,
                              where)
    after = tuple(validate.choice(key("after") + "[]", a, AFTER_STEPS, where)
                  for a in _unique_list(key("after"), c.get("after", list(AFTER_STEPS)), where))
    conversion = measured.Conversion()
    if "lab_grain_densities_g_cm3" in c:
        rho = c["lab_grain_densities_g_cm3"]
        if not (isinstance(rho, list) and len(rho) == 2):
            raise InputError(key("lab_grain_densities_g_cm3"), rho,
                             CAMPAIGN_KEYS["lab_grain_densities_g_cm3"], where)
        conversion = measured.Conversion(*(
            validate.number(key("lab_grain_densities_g_cm3") + "[]", r, 0.5, 10, unit="g/cm3",
                            where=where) for r in rho))
    lab = None
    if "lab_data" in c:
        if not isinstance(c["lab_data"], str):
            raise InputError(key("lab_data"), c["lab_data"], CAMPAIGN_KEYS["lab_data"], where)
        lab = (base / c["lab_data"]).resolve()
        try:   # the one reader of measured data checks the file now, before any run starts
            measured.read(lab, conversion)
        except InputError as exc:
            raise InputError(key("lab_data"), c["lab_data"], f"{CAMPAIGN_KEYS['lab_data']} "
                             f"({exc})", where) from None
    raw = {s: data.get(s, {}) for s in SECTION_TYPES}
    by_test = {}
    if isinstance(raw["loading"], dict):   # [loading.<test>] tables: keys for one test only
        by_test = {t: raw["loading"][t] for t in TESTS if t in raw["loading"]}
        raw["loading"] = {k: v for k, v in raw["loading"].items() if k not in by_test}
    sections = {s: section_values(s, v, where) for s, v in raw.items()}
    loading_by_test = {t: section_values("loading", v, where, name=f"loading.{t}")
                       for t, v in by_test.items()}
    campaign = Campaign(name=name, engine=engine, profile=profile, tests=tests,
                        fine_fractions=h_list, sigma3_MPa=s3_list, seeds=seeds, timeout_s=timeout,
                        retries=retries, after=after, specimen=sections["specimen"],
                        material=Material(**sections["material"]),
                        options=ModelOptions(**sections["options"]), loading=sections["loading"],
                        source=source, lab_data=lab, lab_conversion=conversion,
                        test_threads=threads, fit_bootstrap=fit_bootstrap,
                        loading_by_test=loading_by_test, specimens=sharing)
    try:   # the expansion checks what only the combination can (e.g. layers against coarse size)
        campaign.run_specs()
    except InputError as exc:
        raise InputError(exc.field, exc.value, exc.allowed, where) from None
    return campaign


def _unique_list(name: str, value: object, where: str) -> list:
    if not isinstance(value, list) or not value:
        raise InputError(name, value, "a non-empty list", where)
    seen = []
    for v in value:
        if v in seen:
            raise InputError(name, value, f"a list without duplicate points ({v!r} appears twice)",
                             where)
        seen.append(v)
    return value


def section_values(section: str, values: object, where: str, name: str = "") -> dict:
    """Check a section's keys against its dataclass fields and its values by constructing it
    (a campaign file's sections, its [loading.<test>] tables as ``name``, and `rfca run
    --option`)."""
    cls = SECTION_TYPES[section]
    name = name or section
    if not isinstance(values, dict):
        raise InputError(f"[{name}]", values, "a table of keys", where)
    allowed = [f.name for f in fields(cls) if f.name not in NOT_SETTABLE.get(section, set())]
    for k in values:
        if k not in allowed:
            tables = (f", or a table [loading.<test>] of them for one test ({', '.join(TESTS)})"
                      if name == "loading" else "")
            raise InputError(f"{name}.{k}", values[k], "one of the keys " + ", ".join(allowed)
                             + tables, where)
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    probe = {"specimen": lambda: specimen.profile("paper").specimen(0.5, **values),
             "loading": lambda: LoadingSpec(test="triaxial", **values),
             "material": lambda: Material(**values), "options": lambda: ModelOptions(**values)}
    try:
        probe[section]()
    except InputError as exc:
        raise InputError(f"{name}.{exc.field}", exc.value, exc.allowed, where) from None
    except TypeError as exc:
        raise InputError(f"[{name}]", values, f"values of the documented types ({exc})",
                         where) from None
    return values
