"""The small typed hierarchy of rfca errors; every message says what to do."""
from __future__ import annotations


class RfcaError(Exception):
    """Base of every error rfca raises on purpose."""


class InputError(RfcaError, ValueError):
    """A user-supplied value is out of range or of the wrong type."""

    def __init__(self, field: str, value: object, allowed: str, where: str = "") -> None:
        self.field, self.value, self.allowed, self.where = field, value, allowed, where
        prefix = f"{where}: " if where else ""
        super().__init__(f"{prefix}{field} = {value!r} is invalid; allowed: {allowed}")

    def __reduce__(self):   # rebuilt from its fields when it crosses a process (Dask workers)
        return type(self), (self.field, self.value, self.allowed, self.where)


class EngineNotFound(RfcaError):
    """The DEM engine executable is not installed."""


class EngineFailed(RfcaError):
    """The engine crashed, timed out, produced NaN or an incomplete run."""

    def __init__(self, reason: str, run_dir: str, log_tail: str = "") -> None:
        self.reason, self.run_dir, self.log_tail = reason, run_dir, log_tail
        msg = f"run failed ({reason}) in {run_dir}; the log is kept there"
        if log_tail:
            msg += "\n--- log tail ---\n" + log_tail
        super().__init__(msg)

    def __reduce__(self):
        return type(self), (self.reason, self.run_dir, self.log_tail)


class ParseError(RfcaError):
    """An engine output file is missing or malformed."""


class UntrustedFit(RfcaError):
    """A fit has too few points or too poor a quality to report a number."""
