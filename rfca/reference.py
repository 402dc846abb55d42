"""The reference pages' tables, generated from the code: every campaign-file key with the range its
own validation accepts (probed: the key set to a value no check accepts, the check's message read
back), its type, unit and default; every ``rfca`` flag from the argument parser. The documentation
site renders these (docs/hooks/reference.py), so a reference page cannot drift from the code."""
from __future__ import annotations

import argparse
import ast
import inspect
import io
import textwrap
import tokenize
from dataclasses import MISSING, dataclass, fields
from typing import Any

from . import campaign, specimen
from .errors import InputError
from .materials import Material, ModelOptions
from .runspec import LoadingSpec

NOT_A_VALUE = object()   # accepted by no check: the error then states what is allowed
MINIMAL_CAMPAIGN = {"engine": "yade", "profile": "tiny", "tests": ["uct"], "fine_fractions": [0.3],
                    "seeds": [1]}
TOML_TYPES = {"float": "number", "int": "integer", "bool": "boolean", "str": "string",
              "tuple[float, float]": "array of 2 numbers", "tuple[float, ...]": "array of numbers"}
UNIT_SUFFIXES = (("_kg_m3", "kg/m^3"), ("_g_cm3", "g/cm3"), ("_per_s", "1/s"), ("_MPa", "MPa"),
                 ("_mm", "mm"), ("_deg", "deg"), ("_s", "s"))
# Keys whose dataclass carries no comment of its own (Table 3's terms, the campaign's loading)
DESCRIPTIONS = {
    "campaign.engine": "the engine of the test stage (the packer is [specimen] packer)",
    "campaign.profile": "the specimen scaling ('rfca profiles'); [specimen] keys override it",
    "campaign.tests": "the laboratory tests run on every specimen",
    "campaign.fine_fractions": "the fine-aggregate fractions H (the DEM's: share of solid area)",
    "campaign.after": "what follows the runs: the fits (fits.json) and the report (report/)",
    "loading.density_scaling": "loading timestep in multiples of the true-mass one, each disc's "
                               "inertia scaled to be stable at it (1: true masses)",
    "loading.fast_rate_factor": "the platen's speed times this until the share "
                                "fast_rate_until_broken of the bonds has broken (1: one rate)",
    "loading.fast_rate_until_broken": "the share of broken bonds that ends the fast start",
    "material.linear_contact_modulus_MPa": "modulus of the unbonded (linear) contacts, Table 3",
    "material.contact_kn_over_ks": "normal-to-shear stiffness ratio of the contacts",
    "material.bond_modulus_MPa": "modulus of the parallel bonds (the binder), Table 3",
    "material.bond_kn_over_ks": "normal-to-shear stiffness ratio of the bonds",
    "material.bond_tensile_strength_MPa": "tensile strength of a bond",
    "material.bond_cohesion_MPa": "cohesion (shear strength) of a bond",
    "material.friction_angle_deg": "friction angle between grains",
    "material.density_kg_m3": "grain density (Table 3's 2.5 read as 2,500 kg/m^3)",
    "material.thickness_mm": "out-of-plane thickness of the 2D specimen",
    "material.local_damping": "local (non-viscous) damping of the discs' motion",
    "specimen.width_mm": "specimen width",
    "specimen.height_mm": "specimen height",
    "specimen.porosity": "target porosity the particle counts are computed for (Eq. 2-3)",
    "specimen.fine_diameter_mm": "[min, max] diameter of the fine discs",
    "specimen.coarse_diameter_mm": "[min, max] diameter of the coarse discs",
    "specimen.n_layers": "layers the specimen is filled and compacted in",
    "specimen.fill_area_fraction": "solid share of each layer's loose fill",
    "specimen.compaction_stress_MPa": "the wall stress the compaction of a layer stops at",
    "specimen.packer": "the engine that fills and compacts the specimen",
    "loading.strain_rate_per_s": "axial strain rate of the platen",
    "loading.snapshot_stresses_MPa": "axial stresses at which contact tables are written",
}


@dataclass(frozen=True)
class Key:
    """One key of a campaign file."""

    section: str
    name: str
    type: str
    unit: str
    allowed: str
    default: str
    description: str

    @property
    def path(self) -> str:
        return f"{self.section}.{self.name}"


def _unit(name: str) -> str:
    return next((unit for suffix, unit in UNIT_SUFFIXES if name.endswith(suffix)), "")


def _comments(cls: type) -> dict[str, str]:
    """The comment on or just above each field of a dataclass, read from its source."""
    source = textwrap.dedent(inspect.getsource(cls))
    found: dict[str, str] = {}
    above: list[str] = []
    names = {node.lineno: node.target.id for node in ast.walk(ast.parse(source))
             if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)}
    inline = {tok.start[0]: tok.string.lstrip("# ").strip()
              for tok in tokenize.generate_tokens(io.StringIO(source).readline)
              if tok.type == tokenize.COMMENT}
    for number, line in enumerate(source.splitlines(), 1):
        stripped = line.strip()
        if number in names:
            own = inline.get(number) if not stripped.startswith("#") else None
            found[names[number]] = own or " ".join(above)
            above = []
        elif stripped.startswith("#"):
            above.append(stripped.lstrip("# ").strip())
        else:
            above = []
    return {k: v for k, v in found.items() if v}


def _allowed(build, value_for) -> str:
    """What the validation allows: the message of the error that a value no check accepts
    raises (``value_for`` makes that value)."""
    for bad in (NOT_A_VALUE, "not a value", -1e300, 1e300):
        try:
            build(value_for(bad))
        except InputError as exc:
            return exc.allowed
        except (TypeError, ValueError):
            continue
    return "any value of the type"


def _tuple_allowed(build, default: tuple) -> str:
    """The allowed values of each element of a tuple-valued key, in order; a bound that moves
    with the element before it is named after that element."""
    def element(i: int, values: tuple) -> str:
        return _allowed(build, lambda bad: tuple(bad if j == i else v
                                                 for j, v in enumerate(values)))
    if len(default) != 2:
        return element(0, default)
    second = element(1, default)
    if element(1, (default[0] / 2, default[1])) != second:
        second = second.replace(f"{default[0]:g}", "value[0]")
    return f"[0]: {element(0, default)}; [1]: {second}"


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, str):
        return f'"{value}"'
    return f"{value:g}" if isinstance(value, float) else str(value)


def _section_keys(section: str) -> list[Key]:
    cls = campaign.SECTION_TYPES[section]
    comments = _comments(cls)
    keys = []
    skip = campaign.NOT_SETTABLE.get(section, set())
    profiles = {name: p.specimen(0.3) for name, p in specimen.PROFILES.items()}
    for f in fields(cls):
        if f.name in skip:
            continue
        default = f.default if f.default is not MISSING else None
        if section == "specimen":
            per_profile = {name: getattr(spec, f.name) for name, spec in profiles.items()}
            if len(set(per_profile.values())) > 1:
                shown = ", ".join(f"{n}: {_show(v)}" for n, v in per_profile.items())
            else:
                shown = _show(default)

            def build(v, name=f.name):
                return specimen.profile("paper").specimen(0.5, **{name: v})
        else:
            shown = _show(default)

            def build(v, name=f.name):
                return LoadingSpec(test="triaxial", **{name: v}) if section == "loading" \
                    else cls(**{name: v})
        kind = TOML_TYPES.get(str(f.type), str(f.type))
        allowed = (_tuple_allowed(build, default) if isinstance(default, tuple)
                   else _allowed(build, lambda bad: bad))
        description = DESCRIPTIONS.get(f"{section}.{f.name}") or comments.get(f.name, "")
        keys.append(Key(section, f.name, kind, _unit(f.name), allowed, shown, description))
    return keys


def _campaign_keys() -> list[Key]:
    defaults = campaign.parse({"campaign": dict(MINIMAL_CAMPAIGN)}, where="defaults.toml")
    keys = []
    for name, description in campaign.CAMPAIGN_KEYS.items():
        def build(v, name=name):
            campaign.parse({"campaign": {**MINIMAL_CAMPAIGN, name: v}})
        try:
            campaign.parse({"campaign": {k: v for k, v in MINIMAL_CAMPAIGN.items() if k != name}})
            required = False
        except InputError:
            required = True
        value = getattr(defaults, name, None)
        if name == "name":
            shown = "the file's name without .toml"
        elif name == "lab_grain_densities_g_cm3":
            value = defaults.lab_conversion
            shown = _show((value.rho_fine_g_cm3, value.rho_coarse_g_cm3))
        elif required:
            shown = "required"
        elif value is None:
            shown = "none"
        else:
            shown = _show(value)
        list_valued = isinstance(value, tuple) or name in ("tests", "fine_fractions",
                                                          "sigma3_MPa", "seeds", "after")
        if list_valued:
            allowed = _allowed(build, lambda bad: [bad])
        else:
            allowed = _allowed(build, lambda bad: bad)
        kind = ("array" if list_valued else "string" if name in ("name", "engine", "profile",
                                                                "lab_data")
                else "array of 2 numbers" if name == "lab_grain_densities_g_cm3"
                else "integer" if name in ("retries", "test_threads") else "number")
        if name == "lab_grain_densities_g_cm3":
            allowed = _allowed(build, lambda bad: [bad, bad])
        keys.append(Key("campaign", name, kind, _unit(name), allowed, shown,
                        DESCRIPTIONS.get(f"campaign.{name}", description)))
    return keys


def campaign_keys() -> list[Key]:
    """Every key a campaign file accepts, section by section."""
    return [*_campaign_keys(), *(k for s in campaign.SECTION_TYPES for k in _section_keys(s))]


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def campaign_markdown() -> str:
    """The campaign-file reference tables, one per section."""
    out = []
    for section in ("campaign", *campaign.SECTION_TYPES):
        out += [f"### [{section}]", "", "| key | type | unit | allowed | default | meaning |",
                "|---|---|---|---|---|---|"]
        out += [f"| `{k.name}` | {k.type} | {k.unit} | {_cell(k.allowed)} | {_cell(k.default)} | "
                f"{_cell(k.description)} |" for k in campaign_keys() if k.section == section]
        out.append("")
    return "\n".join(out)


@dataclass(frozen=True)
class Flag:
    """One option or positional argument of an ``rfca`` command."""

    command: str
    names: tuple[str, ...]
    metavar: str
    default: str
    help: str


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def cli_flags() -> list[Flag]:
    """Every flag of every ``rfca`` command, as the parser declares it."""
    from .cli import build_parser
    flags = []
    for command, sub in _subcommands(build_parser()).items():
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            if action.choices:
                metavar = "{" + ",".join(map(str, action.choices)) + "}"
            elif action.nargs == 0:
                metavar = ""
            else:
                mv = action.metavar or action.dest.split(".")[-1].upper()
                metavar = " ".join(mv) if isinstance(mv, tuple) else mv
            default = ("" if action.default is None or action.default is False
                       or action.required else _show(action.default))
            flags.append(Flag(command, tuple(action.option_strings) or (action.dest,), metavar,
                              "required" if action.required else default, action.help or ""))
    return flags


def cli_markdown(command: str) -> str:
    """One command's one line, example and flags table."""
    from .cli import COMMANDS
    line, example = COMMANDS[command]
    rows = ["| flag | value | default | meaning |", "|---|---|---|---|"]
    for f in cli_flags():
        if f.command == command:
            rows.append(f"| `{', '.join(f.names)}` | {_cell(f.metavar)} | {_cell(f.default)} | "
                        f"{_cell(f.help)} |")
    return "\n".join([f"{line[0].upper()}{line[1:]}.", "", "```", example, "```", "",
                      *rows, ""])


def effects_markdown() -> str:
    """The effect library as a table, then each effect's physical range with its source."""
    from .effects import EFFECTS, settings_text
    rows = ["| effect | `[options]` key | off | plausible | physical | allowed | unit | physics |",
            "|---|---|---|---|---|---|---|---|"]
    ranges = ["", "| effect | physical range | used as | source and reasoning |",
              "|---|---|---|---|"]
    for e in EFFECTS:
        key = f"`{e.switch}` + `{e.key}`" if e.switch else f"`{e.key}`"
        physical = f"{e.physical[0]:g} to {e.physical[1]:g}"
        rows.append(f"| `{e.name}` | {key} | {e.off:g} | {e.plausible[0]:g} to "
                    f"{e.plausible[1]:g} | {physical} | {e.allowed[0]:g} to {e.allowed[1]:g} | "
                    f"{e.unit} | {_cell(e.physics)}"
                    + (f" On a base whose options refuse it, `{settings_text(dict(e.needs))}` "
                       "admits it." if e.needs else "") + " |")
        used = "hard cut" if e.prior_sd is None else f"prior (tails sd {e.prior_sd:g})"
        span = f"{physical} {e.unit}".rstrip()
        ranges.append(f"| `{e.name}` | {span} | {used} | {_cell(e.source)} |")
    return "\n".join(rows + ranges) + "\n"


def quantities_markdown() -> str:
    """The quantities measured data may name, as an inline list."""
    from .measured import QUANTITIES
    return ", ".join(f"`{q}`" for q in QUANTITIES)
