"""MkDocs hook: fills the reference markers of a page with tables generated from rfca's code
(rfca/reference.py), so that the flags, campaign keys and effects on the site are the code's."""
from __future__ import annotations

import re

from rfca import reference

MARKER = re.compile(r"<!-- rfca: ([a-z-]+)(?: ([a-z]+))? -->")


def _fill(match: re.Match) -> str:
    kind, arg = match.group(1), match.group(2)
    if kind == "campaign-keys":
        return reference.campaign_markdown()
    if kind == "effects":
        return reference.effects_markdown()
    if kind == "quantities":
        return reference.quantities_markdown()
    if kind == "command" and arg:
        return reference.cli_markdown(arg)
    raise ValueError(f"unknown reference marker {match.group(0)}")


def on_page_markdown(markdown: str, **_) -> str:
    return MARKER.sub(_fill, markdown)
