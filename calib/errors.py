"""Errors a user can fix. The CLI turns each into one clean line and a non-zero exit code."""


class CalibError(Exception):
    """Base of every error meant for the user: the message names the key/file and the fix."""

    exit_code = 2


class SpecError(CalibError):
    """A campaign/run spec is invalid (unknown key, wrong type, value out of range)."""


class InputError(CalibError):
    """An input file (STL, measured CSV, results CSV) is missing or malformed."""


class EngineError(CalibError):
    """The engine is missing, failed, or produced output that cannot be trusted."""

    exit_code = 3


class StatsError(CalibError):
    """The data cannot support the requested analysis (too few runs, missing columns...)."""
