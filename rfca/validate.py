"""Checks that turn user values into trusted numbers or named choices before they reach a deck."""
from __future__ import annotations

import math
from typing import Iterable

from .errors import InputError

TIMEOUT_S = (1, 7 * 24 * 3600)   # an engine's timeout: a second to a week


def number(field: str, value: object, lo: float | None = None, hi: float | None = None, *,
           lo_open: bool = False, hi_open: bool = False, unit: str = "", integer: bool = False,
           where: str = "") -> float | int:
    """Return ``value`` as a finite float (or int) inside the stated range, else raise InputError."""
    allowed = _range_text(lo, hi, lo_open, hi_open, unit, integer)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(field, value, allowed, where)
    if integer and not float(value).is_integer():
        raise InputError(field, value, allowed, where)
    x = float(value)
    if not math.isfinite(x):
        raise InputError(field, value, allowed, where)
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise InputError(field, value, allowed, where)
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise InputError(field, value, allowed, where)
    return int(x) if integer else x


def choice(field: str, value: object, choices: Iterable[str], where: str = "") -> str:
    """Return ``value`` if it is one of ``choices``, else raise InputError listing them."""
    options = tuple(choices)
    if not isinstance(value, str) or value not in options:
        raise InputError(field, value, "one of " + ", ".join(options), where)
    return value


def _range_text(lo, hi, lo_open, hi_open, unit, integer) -> str:
    kind = "an integer" if integer else "a number"
    if lo is None and hi is None:
        return kind
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f"{kind} in {left}{lo_s}, {hi_s}{right}" + (f" {unit}" if unit else "")
