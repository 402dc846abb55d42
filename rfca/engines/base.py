"""The engine interface and the safe deck renderer that every engine shares.

An engine is split as in ASE's generic file-IO calculators: a *profile* (which executable, which
version, how to launch it safely) and the engine's knowledge (how to write decks for a run spec,
which files come out, how to read them into engine-neutral tables).
"""
from __future__ import annotations

import json
import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol

import jinja2
import pandas as pd

from ..errors import ParseError

TEMPLATES = Path(__file__).resolve().parents[1] / "templates"   # templates/ of the checkout
COMPLETION_MARKER = "RFCA_DECK_COMPLETE"
PROGRESS_MARKER = "RFCA_PROGRESS"  # followed by a JSON object on the same log line


class Literal(str):
    """A string that has been quoted for a deck's language and may be inserted as it is."""


def _finalize(value: object) -> str:
    """Only numbers, lists of numbers and quoted literals may reach a deck."""
    if isinstance(value, Literal):
        return value
    if isinstance(value, jinja2.Undefined):
        return str(value)  # StrictUndefined raises here: a missing value is an error, not a blank
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, numbers.Integral):   # NumPy's too: their repr is not a Python literal
        return repr(int(value))
    if isinstance(value, numbers.Real):
        if not math.isfinite(value):
            raise jinja2.TemplateError(f"non-finite number {value!r} cannot reach a deck")
        return repr(float(value))
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_finalize(v) for v in value) + "]"
    raise jinja2.TemplateError(
        f"a value of type {type(value).__name__} ({value!r:.40}) reached a deck unquoted; "
        "pass numbers, or strings through the q filter")


def make_environment(engine: str, quote: Callable[[str], str]) -> jinja2.Environment:
    """A Jinja2 environment for ``templates/<engine>/`` with StrictUndefined and value checks."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES / engine)),
                             undefined=jinja2.StrictUndefined, finalize=_finalize,
                             keep_trailing_newline=True, autoescape=False)
    env.filters["q"] = lambda s: Literal(quote(str(s)))
    return env


def read_json(path: Path) -> dict:
    """A JSON file a deck wrote, or a ParseError saying it is missing or malformed."""
    if not path.exists():
        raise ParseError(f"{path} is missing: the deck did not write it")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ParseError(f"{path} is malformed: {exc}") from exc


def python_literal(s: str) -> str:
    """A Python string literal for any text (repr escapes quotes, newlines and backslashes)."""
    return repr(s)


@dataclass(frozen=True)
class EngineProfile:
    """Machine knowledge: where the engine is and which version it is."""

    name: str
    executable: str
    version: str


@dataclass
class EngineOutputs:
    """Engine-neutral raw results of one test, in SI units (parsers turn them into user tables)."""

    particles: pd.DataFrame      # id, class, x_m, y_m, r_m at the start of loading
    curve: pd.DataFrame          # iter, time_s, axial_strain, lateral_strain, sigma_axial_Pa, ...
    breaks: pd.DataFrame         # id1, id2, mode, iter, time_s, axial_strain, x_m, y_m
    contacts: dict[str, pd.DataFrame]  # label -> id1, id2, r1_m, r2_m, x_m, y_m, fn_N, bonded
    summary: dict
    # VTK snapshots: "index" (label, iter, time_s, axial_strain; label "step" between the
    # contact-table moments), "discs" (iter, id, x_m, y_m, vx_m_s, vy_m_s, wz_rad_s) and
    # "contacts" (iter, id1, id2, fn_N, fs_N, bonded: every disc-disc interaction)
    snapshots: dict[str, pd.DataFrame]


class Engine(Protocol):
    """What the runner needs from an engine module."""

    name: str

    def profile(self) -> EngineProfile: ...

    def specimen_params(self, spec, material, options, loose: pd.DataFrame) -> dict: ...

    def specimen_inputs(self, spec, material, options, loose: pd.DataFrame) -> dict[str, str]: ...

    def test_params(self, run_spec) -> dict: ...

    def test_inputs(self, run_spec) -> dict[str, str]: ...

    def argv(self, profile: EngineProfile, deck: str, threads: int = 1) -> list[str]:
        """The command that runs ``deck`` in its directory on ``threads`` threads (1: results
        bit-reproducible)."""
        ...

    def default_threads(self, n_discs: int) -> int:
        """Threads (or MPI ranks) for one specimen build of ``n_discs`` discs alone on this
        machine, where they pay for the reproducibility they cost."""
        ...

    def reproducibility(self, threads: int) -> str | None:
        """None when a deck run on ``threads`` threads gives the same bytes every time, whether
        or not it was interrupted and resumed; otherwise why it does not."""
        ...

    def specimen_decks(self, inputs: dict[str, str]) -> list[tuple[str, list[str]]]:
        """The specimen stage's decks among ``inputs``, in the order they run, each with the
        files that show it finished (a resumed build skips those)."""
        ...

    def expected_specimen_files(self) -> list[str]: ...

    def checkpoint_files(self) -> list[str]:
        """Files a deck (the specimen's or the test's, each in its own directory) writes at its
        checkpoints and resumes from when they exist."""
        ...

    def expected_test_files(self) -> list[str]: ...

    def read_packing(self, workdir: Path) -> tuple[pd.DataFrame, dict]:
        """The packing in mm (id, class, x_mm, y_mm, r_mm) and the build record (height_m,
        steps, layers, wall_stress_Pa, seating_stop, seating_steps, checkpoint_wall_s)."""
        ...

    def read_outputs(self, workdir: Path) -> EngineOutputs: ...
