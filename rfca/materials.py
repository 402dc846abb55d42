"""Micro-parameters at the user's level (the paper's Table 3 terms) and the named model options.

How these map onto an engine's own parameters lives in that engine's module (docs/mapping.md).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

from . import validate
from .errors import InputError
from .specimen import REFERENCE_FINE_FRACTION

BOND_AREA_LAWS = ("pfc2d", "yade")
# "parallel" (the default): PFC's linear parallel bond (a bending moment in the tensile criterion,
# the linear contact in parallel acting in compression only; docs/parallel-bond.md): at paper size,
# H = 0.1, it gives 1.63 MPa and 388 MPa at the platens against PFC2D's 1.15 and Eq. 4's 378, where
# "cohesive", YADE's CohFrictPhys bond (breaks on its normal or shear force over its area, no
# moment), gives 2.54 and 435 (docs/mapping.md).
BOND_MODELS = ("cohesive", "parallel")


@dataclass(frozen=True)
class Material:
    """Table 3 of the paper, in MPa, degrees, kg/m^3 and mm."""

    linear_contact_modulus_MPa: float = 75.0
    contact_kn_over_ks: float = 1.2
    bond_modulus_MPa: float = 296.0
    bond_kn_over_ks: float = 1.2
    bond_tensile_strength_MPa: float = 0.3
    bond_cohesion_MPa: float = 1.5
    friction_angle_deg: float = 30.0
    # Table 3 prints "2.5 g/m^2"; read as 2500 kg/m^3 (quartz and fly ash are 2.2-2.7 g/cm^3).
    density_kg_m3: float = 2500.0
    thickness_mm: float = 1.0
    local_damping: float = 0.7

    def __post_init__(self) -> None:
        v = validate.number
        v("linear_contact_modulus_MPa", self.linear_contact_modulus_MPa, 0, 1e5, lo_open=True, unit="MPa")
        v("contact_kn_over_ks", self.contact_kn_over_ks, 0.1, 10)
        v("bond_modulus_MPa", self.bond_modulus_MPa, 0, 1e5, unit="MPa")
        v("bond_kn_over_ks", self.bond_kn_over_ks, 0.1, 10)
        v("bond_tensile_strength_MPa", self.bond_tensile_strength_MPa, 0, 1e3, unit="MPa")
        v("bond_cohesion_MPa", self.bond_cohesion_MPa, 0, 1e3, unit="MPa")
        v("friction_angle_deg", self.friction_angle_deg, 0, 89, unit="deg")
        v("density_kg_m3", self.density_kg_m3, 100, 20000, unit="kg/m^3")
        v("thickness_mm", self.thickness_mm, 0.01, 1000, unit="mm")
        v("local_damping", self.local_damping, 0, 0.95)

    def to_dict(self) -> dict:
        return asdict(self)


# The allowed range of every numeric model option (validation and the effect registry share it).
OPTION_RANGES: dict[str, tuple[float, float, str]] = {
    "rolling_stiffness": (0.0, 10.0, ""),
    "rolling_strength": (0.0, 10.0, ""),
    "platen_friction_deg": (0.0, 89.0, "deg"),
    "fine_stiffness_factor": (0.01, 100.0, ""),
    "bond_gap_factor": (1.0, 1.5, ""),
    "binder_dilution_exponent": (0.0, 3.0, ""),
    "bond_strength_weibull_modulus": (1.0, 100.0, ""),   # or 0: all bonds equally strong
    "fine_bond_strength_factor": (0.01, 100.0, ""),
    "porosity_slope_per_H": (-0.2, 0.2, "per unit H"),
    "bond_moment_factor": (0.0, 1.0, ""),
    "bond_radius_multiplier": (0.1, 1.0, ""),
    "genesis_porosity": (0.03, 0.3, ""),   # or 0: the packing as compacted
}


def zero_or_in_range(name: str, value: object, zero_means: str) -> None:
    """An option that is off at 0 and otherwise in its OPTION_RANGES range."""
    lo, hi, _ = OPTION_RANGES[name]
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or not (value == 0 or lo <= value <= hi)):
        raise InputError(name, value, f"0 ({zero_means}) or a number in [{lo:g}, {hi:g}]")


@dataclass(frozen=True)
class ModelOptions:
    """Physical effects as named switches and knobs (rfca/effects.py lists them with their
    physics, off values and plausible ranges; docs/mapping.md says how each reaches the deck)."""

    bond_model: str = "parallel"          # BOND_MODELS: PFC's parallel bond or YADE's cohesive bond
    bond_moment_factor: float = 1.0       # parallel bond: beta of sigma = F/A + beta |M| R / I
    bond_radius_multiplier: float = 1.0   # parallel bond: lambda, bond radius = lambda min(R1, R2)
    contact_release: bool = False         # parallel bond: no force locked in at bonding (PFC's reference gap)
    genesis_porosity: float = 0.0         # packing compressed to this porosity before bonding; 0: as compacted
    bond_area_law: str = "pfc2d"          # bond area 2 min(R) t (PFC2D) or min(R)^2 (YADE's own)
    rolling_resistance: bool = False      # moment law at contacts (CohFrictMat.momentRotationLaw)
    rolling_stiffness: float = 0.25       # alphaKr: kr = alphaKr * ks * R1 R2
    rolling_strength: float = 0.1         # etaRoll: maximum moment = etaRoll * R * Fn
    platen_friction_deg: float = 0.0      # friction between specimen and platens or lateral walls
    fine_stiffness_factor: float = 1.0    # per-class stiffness: fine discs' moduli times this
    bond_gap_factor: float = 1.15         # pairs closer than factor * (R1 + R2) are bonded
    binder_dilution_exponent: float = 0.0  # bond strengths times (S_ref / S(H))^n
    bond_strength_weibull_modulus: float = 0.0  # per-bond Weibull strengths, mean nominal; 0 = equal
    fine_bond_strength_factor: float = 1.0  # strength of bonds touching a fine disc times this
    porosity_slope_per_H: float = 0.0     # porosity changed by slope * (H - 0.3) before bonding

    def __post_init__(self) -> None:
        validate.choice("bond_model", self.bond_model, BOND_MODELS)
        validate.choice("bond_area_law", self.bond_area_law, BOND_AREA_LAWS)
        if self.bond_model == "parallel" and self.bond_area_law != "pfc2d":
            raise InputError("bond_area_law", self.bond_area_law, "'pfc2d' with bond_model = "
                             "'parallel' (its area is 2 bond_radius_multiplier min(R) t)")
        for name in ("rolling_resistance", "contact_release"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(name, getattr(self, name), "true or false")
        if self.contact_release and self.bond_model != "parallel":
            raise InputError("contact_release", self.contact_release, "false with bond_model = "
                             f"{self.bond_model!r} (it releases the parallel bond's linear contact)")
        for name, (lo, hi, unit) in OPTION_RANGES.items():
            if name not in ("bond_strength_weibull_modulus", "genesis_porosity"):
                validate.number(name, getattr(self, name), lo, hi, unit=unit)
        zero_or_in_range("bond_strength_weibull_modulus", self.bond_strength_weibull_modulus,
                         "every bond at the nominal strength")
        zero_or_in_range("genesis_porosity", self.genesis_porosity, "the packing as compacted")
        if (self.bond_model == "parallel" and not self.contact_release
                and (self.genesis_porosity != 0 or self.porosity_slope_per_H != 0)):
            # the compression's overlaps would stay in the linear contacts as force: on a tiny
            # H = 0.7 specimen at slope -0.1, 933 of 938 bonds broke before loading
            raise InputError("contact_release", self.contact_release, "true with bond_model = "
                             "'parallel' and a compression before bonding (genesis_porosity "
                             f"{self.genesis_porosity:g}, porosity_slope_per_H "
                             f"{self.porosity_slope_per_H:g}): the linear contacts would keep the "
                             "force of the overlaps it makes and break the bonds before loading")

    def to_dict(self) -> dict:
        return asdict(self)

    def porosity_change(self, fine_fraction: float) -> float:
        """density_by_H: the porosity change slope * (H - 0.3) of a specimen at this H (exactly 0
        at H = 0.3 or with no slope)."""
        if self.porosity_slope_per_H == 0 or fine_fraction == REFERENCE_FINE_FRACTION:
            return 0.0
        return self.porosity_slope_per_H * (fine_fraction - REFERENCE_FINE_FRACTION)
