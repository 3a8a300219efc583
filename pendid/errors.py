"""Exceptions pendid raises for bad input and failed computations.

They subclass the builtins so that callers can catch ``ValueError`` or
``RuntimeError`` as usual; the CLI turns each into one line on stderr and
exit code 2, without a traceback.
"""

from typing import Iterable

__all__ = [
    "PendidError", "ConfigError", "DataError", "IdentificationError", "ResultExistsError", "OutputError",
    "shown", "close_names", "did_you_mean", "have",
]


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


# ------------------------------------------------------------ message parts
def shown(value: object) -> str:
    """A value found in a file or config as a user reads it in a message.

    Numbers print plainly (``nan``, ``0.5``, ``3``: a NumPy scalar as the
    number it holds, not ``np.float64(nan)``); strings and everything else
    keep their ``repr`` (quoted, line breaks escaped).
    """
    import numbers

    if isinstance(value, numbers.Number) and not isinstance(value, bool):
        return str(value)  # str of a NumPy scalar is its number (repr is np.float64(...) since NumPy 2)
    return repr(value)


def close_names(name: object, choices: Iterable[str]) -> list[str]:
    """Up to three names of ``choices`` close to ``name`` (``difflib.get_close_matches``), best first."""
    import difflib

    if not isinstance(name, str) or not name:
        return []
    choices = [str(c) for c in choices]
    found = difflib.get_close_matches(name, choices, n=3, cutoff=0.6)
    if not found:  # a difference of case only ('rm' for 'Rm') is a close match too
        found = [c for c in choices if c.lower() == name.lower()]
    return found


def did_you_mean(name: object, choices: Iterable[str]) -> str:
    """``"did you mean 'X'?"`` (or ``'X' or 'Y'``) for the names of ``choices`` close to ``name``, else ``""``."""
    found = close_names(name, choices)
    if not found:
        return ""
    quoted = [repr(c) for c in found]
    return "did you mean " + (", ".join(quoted[:-1]) + " or " if len(quoted) > 1 else "") + quoted[-1] + "?"


def have(name: object, choices: Iterable[str], *, empty: str = "none") -> str:
    """The tail of an unknown-name message: ``(did you mean 'X'? have: a, b, c)`` or ``(have: a, b, c)``.

    Parameters
    ----------
    name : str
        The name that was given (and not found).
    choices : iterable of str
        The names that exist.
    empty : str
        What is listed when there are none.
    """
    choices = [str(c) for c in choices]
    hint = did_you_mean(name, choices)
    listed = ", ".join(choices) or empty
    return f"({hint} have: {listed})" if hint else f"(have: {listed})"


def known_keys(root: type, loc: tuple) -> list[str]:
    """The keys a config mapping accepts where a pydantic model reported an unknown key.

    Parameters
    ----------
    root : type
        The pydantic model class that was validated.
    loc : tuple
        The error's location, its last part the unknown key (``("runs", 0, "outptus")``).

    Returns
    -------
    list of str
        Field names (and aliases) of the model(s) at ``loc[:-1]``; empty when
        the path leads to a free-form mapping.  A list index, a mapping key or a
        union's tag keeps the models reached so far.
    """
    import typing

    def models(tp) -> list[type]:
        if isinstance(tp, type) and hasattr(tp, "model_fields"):
            return [tp]
        return [m for arg in typing.get_args(tp) for m in models(arg)]

    current = [root]
    for part in loc[:-1]:
        if not isinstance(part, str):
            continue
        fields = [f for c in current for name, f in c.model_fields.items() if part in (name, f.alias)]
        if fields:
            current = [m for f in fields for m in models(f.annotation)]
    keys: list[str] = []
    for c in current:
        for name, f in c.model_fields.items():
            if not f.exclude:
                keys += [k for k in (f.alias or name,) if k not in keys]
    return keys
