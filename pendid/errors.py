"""Exceptions pendid raises for bad input and failed computations.

They subclass the builtins so that callers can catch ``ValueError`` or
``RuntimeError`` as usual; the CLI turns each into one line on stderr and
exit code 2, without a traceback.
"""

__all__ = ["PendidError", "ConfigError", "DataError", "IdentificationError", "ResultExistsError", "OutputError"]


class PendidError(Exception):
    """Base of every error pendid reports to a user in one line."""


class ConfigError(PendidError, ValueError):
    """A config key, type or value is wrong (names the file and key)."""


class DataError(PendidError, ValueError):
    """A recorded run cannot be used (names the file and column)."""


class IdentificationError(PendidError, RuntimeError):
    """An identification or simulation failed in a way the user must know."""


class ResultExistsError(PendidError, FileExistsError):
    """An output directory already holds a result and overwriting was not asked for."""


class OutputError(PendidError, OSError):
    """An output directory cannot be created, claimed or replaced (names the directory and why)."""
