"""The effect library: physically named model effects, each one numeric knob in a campaign's
[options] with an off value, a plausible range (what a diagnosis fits in) and a physical range
from material data with its source (what a fitted value must lie in to be named); `rfca effects`
lists them. How each reaches the YADE deck: docs/mapping.md, "Effects".
"""
from __future__ import annotations

import json
import math
import textwrap
from dataclasses import asdict, dataclass, replace
from typing import Iterable

from .errors import InputError
from .materials import OPTION_RANGES, ModelOptions
from .runspec import TESTS
from .specimen import REFERENCE_FINE_FRACTION

PRIOR_Z = 2.0   # a prior's value is implausible this many of its tail's sd beyond the range


@dataclass(frozen=True)
class Effect:
    """One effect: its knob ``key`` in [options] (switched on by ``switch`` if it has one), the
    knob's off value, plausible range and unit, its physical range with the source, and the
    tests it acts in."""

    name: str
    physics: str
    key: str
    off: float
    plausible: tuple[float, float]
    unit: str
    physical: tuple[float, float]     # what material data allow, in the knob's unit
    source: str                       # where that range comes from, and the reasoning
    prior_sd: float | None = None     # None: the physical range is a hard cut; a number: a prior,
                                      # flat inside the range with Gaussian tails of this sd
    probe: float = 1.0                # the value a diagnosis screens the effect at
    scale: str = "linear"             # the fit's coordinate: value - off, log(value / off), or
                                      # 1 / value ("inverse": a modulus whose scatter fades as it grows)
    switch: str | None = None         # a boolean key that is true exactly when the knob is not off
    tests: tuple[str, ...] = TESTS
    caveat: str = ""                  # a known limit of how the deck realizes it
    needs: tuple[tuple[str, object], ...] = ()   # [options] settings that admit the effect on
                                                 # a base whose options refuse it

    @property
    def bound(self) -> str:
        """How a diagnosis uses the physical range: "cut" or "prior"."""
        return "cut" if self.prior_sd is None else "prior"

    def implausible(self, value: float) -> str | None:
        """Why a fitted ``value`` is physically implausible (value, range, source), or None: the
        off value (no effect to judge), a value in the physical range, or for a prior one within
        PRIOR_Z sd of its tails."""
        lo, hi = self.physical
        slack = PRIOR_Z * self.prior_sd if self.prior_sd is not None else 0.0
        if value == self.off or lo - slack <= value <= hi + slack:
            return None
        unit = f" {self.unit}" if self.unit else ""
        tail = f" by more than {PRIOR_Z:g} sd ({slack:g}) of its prior" if slack else ""
        return (f"{self.name} = {value:.4g}{unit} lies outside its physical range "
                f"{lo:g} .. {hi:g}{unit}{tail} ({self.bound}; {self.source})")

    @property
    def keys(self) -> tuple[str, ...]:
        """The [options] keys the effect sets."""
        return (self.switch, self.key) if self.switch else (self.key,)

    @property
    def allowed(self) -> tuple[float, float]:
        """The range ModelOptions accepts for the knob (the plausible range lies inside it)."""
        lo, hi, _ = OPTION_RANGES[self.key]
        return lo, hi

    def override(self, value: float, base: ModelOptions | None = None) -> dict[str, object]:
        """The [options] entries that set the effect to ``value`` (checked by ModelOptions on
        ``base``, default the default options: an effect may need another option of the base)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(self.key, value, "a number", f"effect {self.name}")
        if self.switch is None:
            entries: dict[str, object] = {self.key: float(value)}
        elif value == self.off:
            entries = {self.switch: False}
        else:
            entries = {self.switch: True, self.key: float(value)}
        replace(base or ModelOptions(), **entries)   # a clear InputError naming the key and its range
        return entries

    def options(self, value: float, base: ModelOptions | None = None) -> ModelOptions:
        """``base`` (default: the default options) with the effect set to ``value``."""
        return replace(base or ModelOptions(), **self.override(value, base))

    def refusal(self, base: ModelOptions) -> dict | None:
        """Why ``base`` cannot take the effect, and the settings of ``needs`` it lacks that admit
        it (``admitted_by``; None if they do not), or None when it can."""
        try:
            self.options(self.probe, base)
        except InputError as exc:
            admit = {k: v for k, v in self.needs if getattr(base, k) != v}
            try:
                self.options(self.probe, replace(base, **admit))
            except InputError:
                admit = None
            return {"effect": self.name, "reason": f"{exc.field} = {exc.value!r} is refused "
                    f"(allowed: {exc.allowed})", "admitted_by": admit}
        return None

    def value(self, options: ModelOptions) -> float:
        """The effect's knob in ``options`` (its off value when a switch is off)."""
        if self.switch is not None and not getattr(options, self.switch):
            return self.off
        return float(getattr(options, self.key))

    def strength(self, value: float) -> float:
        """The effect's strength on its scale: 0 when off, growing with the effect (a diagnosis
        fits the effect as a multiple of the probe's strength)."""
        if value == self.off:
            return 0.0
        if self.scale == "log":
            return math.log(value / self.off)
        return 1.0 / value if self.scale == "inverse" else value - self.off

    def at_strength(self, s: float) -> float:
        """The knob value of strength ``s`` (the inverse of ``strength``); an inverse-scale knob
        beyond its allowed range is the off value (no scatter left to speak of)."""
        if s == 0:
            return self.off
        if self.scale == "log":
            return self.off * math.exp(s)
        if self.scale == "inverse":
            return self.off if s <= 1.0 / self.allowed[1] else 1.0 / s
        return self.off + s

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(keys=list(self.keys), plausible=list(self.plausible), allowed=list(self.allowed),
                 needs=dict(self.needs),
                 physical=list(self.physical), bound=self.bound,
                 tests=list(self.tests), off_options=self.override(self.off))
        return d


H_REF = f"{REFERENCE_FINE_FRACTION:g}"
EFFECTS: tuple[Effect, ...] = (
    Effect("platen_friction",
           "Friction between the specimen and the loading platens and lateral walls confines the "
           "specimen's ends and raises its apparent strength (no effect in direct tension, "
           "whose grips hold the discs).",
           "platen_friction_deg", 0.0, (0.0, 25.0), "deg", probe=15.0, tests=("uct", "triaxial"),
           physical=(0.0, 31.0),
           source="typical values for steel on mortar or gypsum plaster: friction coefficient "
                  "0.3-0.6 dry (17-31 deg), 0.02-0.1 greased or with lubricated sheets (1-6 deg; "
                  "Labuz & Bridell 1993, lubricated platens in rock compression tests); the paper "
                  "does not say how its platens were treated, so 0 (frictionless) to atan 0.6"),
    Effect("rolling_resistance",
           "A moment at the disc contacts resists rolling as angular grains do; it is limited "
           "to rolling_strength * R * Fn. With the parallel bond it acts at the contacts "
           "without a bond and where a bond broke (an intact bond bends by its own moment); "
           "with the cohesive bond at every contact, bonded or not.",
           "rolling_strength", 0.0, (0.02, 0.5), "", probe=0.2, switch="rolling_resistance",
           physical=(0.0, 0.5),
           source="no direct measurement: etaRoll is the normal force's lever arm over the "
                  "radius, a proxy for grain shape (Iwashita & Oda 1998; Wensrich & Katterfeld "
                  "2012 relate it to angularity); an angular quartz grain's contact face gives "
                  "at most about half its radius, a smooth fly-ash sphere far less: kept wide"),
    Effect("fine_stiffness",
           "The fine class (fly ash) is stiffer or softer than the coarse quartz: the fine "
           "discs' moduli, and harmonically those of their bonds, are multiplied by this factor.",
           "fine_stiffness_factor", 1.0, (0.5, 2.0), "", probe=2.0, scale="log",
           physical=(0.2, 1.0),
           source="quartz grains E about 95 GPa (K 37, G 44 GPa; Mavko et al., The Rock Physics "
                  "Handbook); fly-ash particles are aluminosilicate glass (E about 60-80 GPa, as "
                  "silicate glasses) with gas pores and hollow cenospheres, so a fly-ash disc is "
                  "at most as stiff as a quartz one (0.6-0.85 for solid glass, less if porous or "
                  "hollow); no modulus of this fly ash measured, so the lower end is kept wide"),
    Effect("binder_dilution",
           "A fixed binder mass spread over the grain surface: bond tensile strength and cohesion "
           f"scale with (S_ref / S(H))^n, S the disc perimeter per solid area of the specimen, "
           f"S_ref that of the same profile at H = {H_REF}.",
           "binder_dilution_exponent", 0.0, (0.0, 1.5), "", probe=1.0,
           physical=(0.0, 1.5),
           source="n = 0: bridges independent of the grain surface; n = 1: strength in "
                  "proportion to the binder per unit grain surface (Table 1 keeps G = 50 per "
                  "500 aggregate in every group, a film of thickness 1 / S); above 1, strength "
                  "rising faster than the film, as cemented sands' does with cement content at "
                  "low contents; no exponent measured for gypsum on fly ash and quartz, so the "
                  "plausible range is kept; below 0 (more surface, stronger bonds) is excluded"),
    Effect("bond_strength_scatter",
           "Bond strengths (tensile and cohesion together) are drawn per bond from a Weibull law "
           "of this modulus with the nominal mean, a weakest-link scatter of the cement bridges "
           "(0 = all equal; the scatter fades as the modulus grows).",
           "bond_strength_weibull_modulus", 0.0, (2.0, 20.0), "", probe=4.0, scale="inverse",
           physical=(2.0, 10.0),
           source="Weibull moduli of about 5-12 are typical of mortar and concrete tensile and "
                  "flexural strengths, specimens that average many bonds; one binder bridge "
                  "scatters more (weakest link), about 2-10 for cemented-sand and mortar bonds; "
                  "below 2 the coefficient of variation passes 0.5; no scatter measured for "
                  "this mix (the off value, equal bonds, is the base model and not judged)"),
    Effect("fine_bond_strength",
           "The tensile strength and cohesion of bonds touching a fine disc (types II and III) "
           "are multiplied by this factor: binder bridges on fly ash differ from those on quartz.",
           "fine_bond_strength_factor", 1.0, (0.5, 2.0), "", probe=0.5, scale="log",
           physical=(0.5, 2.0),
           source="no measurement of gypsum's adhesion to fly-ash glass against quartz: smooth "
                  "glassy spheres anchor a bridge less than angular quartz, their size gives "
                  "more, smaller bridges; kept at the plausible range (half to twice)"),
    Effect("density_by_H",
           f"Specimen porosity = the packing's porosity + slope * (H - {H_REF}), set by an affine "
           "compression or expansion before bonding: denser or looser mixes as H grows (the lab "
           "density rises from 2.188 to 2.277 g/cm3 from H = 0.1 to 0.5).",
           "porosity_slope_per_H", 0.0, (-0.2, 0.1), "per unit H", probe=-0.1,
           physical=(-0.2, 0.0), prior_sd=0.013,
           source="Table 1 (Cui et al. 2025): the mix density rises from 2.188 to 2.277 g/cm3 "
                  "from H = 0.1 to 0.5 at a fixed binder; the porosity of its aggregate skeleton "
                  "(rfca.mixture.porosity_slope) falls per unit DEM H by 0.059 +- 0.014 with "
                  "equal grain densities (the paper's assumption), 0.19 +- 0.013 with fly ash at "
                  "2.2 g/cm3 (rfca's default) and 0.02 to 0.31 over ACI 232.2R's fly-ash "
                  "densities of 2.8 to 1.9 g/cm3, while the compacted packing's own porosity "
                  "barely moves with H (0.162 to 0.164 on tiny, H = 0.3 to 0.7): a slope of 0 "
                  "or below, down to the knob's allowed -0.2 (fly ash of about 2.2 g/cm3 or "
                  "denser); a prior, Gaussian tails of the regression's standard error 0.013 "
                  "beyond the range. Measured data with densities at 3 or more H measure the "
                  "slope itself: a diagnosis then fits it as data (docs/methods.md)",
           caveat="Denser than the compacted packing means overlaps. The parallel bond needs "
                  "contact_release = true with it, or its linear contacts keep the overlaps' "
                  "force and break the bonds before loading; released, a denser quick specimen "
                  "is stronger and stiffer (docs/parallel-bond.md). The cohesive bond takes "
                  "them stress-free, but they push the discs apart again once a bond breaks in "
                  "tension: a denser tiny specimen fails earlier and weaker.",
           needs=(("contact_release", True),)),
)
BY_NAME: dict[str, Effect] = {e.name: e for e in EFFECTS}


def effect(name: str) -> Effect:
    """The effect called ``name``, or an InputError listing the library."""
    if name not in BY_NAME:
        raise InputError("effect", name, "one of " + ", ".join(BY_NAME))
    return BY_NAME[name]


def select(names: str | Iterable[str] | None = None) -> tuple[Effect, ...]:
    """The effects named in ``names`` (a comma-separated string or a list; None: all of them),
    in library order."""
    if names is None:
        return EFFECTS
    wanted = [n.strip() for n in names.split(",")] if isinstance(names, str) else list(names)
    chosen = {effect(n).name for n in wanted if n}
    if not chosen:
        raise InputError("effects", names, "a comma-separated list of " + ", ".join(BY_NAME))
    return tuple(e for e in EFFECTS if e.name in chosen)


def settings_text(settings: dict) -> str:
    """[options] settings as a campaign file writes them: ``contact_release = true``."""
    import tomli_w
    return ", ".join(tomli_w.dumps({k: v}).strip() for k, v in settings.items())


def refusal_text(refusal: dict) -> str:
    """An effect left out of a default diagnosis (Effect.refusal): why, and what admits it."""
    admit = refusal["admitted_by"]
    return (f"not tried: with it, {refusal['reason']}"
            + (f"; [options] {settings_text(admit)} in the base campaign admits it" if admit
               else ""))


def as_json() -> str:
    return json.dumps([e.to_dict() for e in EFFECTS], indent=1)


def table_text() -> str:
    """The library as a fixed-width table, each effect's physics, physical range's source and
    caveat beneath its row."""
    header = ("name", "key in [options]", "off", "plausible range", "physical range", "unit",
              "tests")
    rows = []
    for e in EFFECTS:
        keys = " + ".join(e.keys)
        off = "false" if e.switch else f"{e.off:g}"
        physical = f"{e.physical[0]:g} .. {e.physical[1]:g} " + (
            "(cut)" if e.prior_sd is None else f"(prior, sd {e.prior_sd:g})")
        rows.append((e.name, keys, off, f"{e.plausible[0]:g} .. {e.plausible[1]:g}", physical,
                     e.unit or "-", ",".join(e.tests)))
    widths = [max(len(r[i]) for r in (header, *rows)) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(header, widths)).rstrip()]
    for e, row in zip(EFFECTS, rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
        for text in (e.physics, "Physical range: " + e.source + ".",
                     e.caveat and "Caveat: " + e.caveat,
                     "Admitted on a base that refuses it by: [options] "
                     + settings_text(dict(e.needs)) + "." if e.needs else ""):
            lines.extend(textwrap.wrap(text, 96, initial_indent="    ", subsequent_indent="    "))
    return "\n".join(lines)

