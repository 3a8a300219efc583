"""A package (or module) that is also a function: ``pendid.identify(model, runs)`` beside ``pendid.identify.Identifier``.

Kept apart from :mod:`pendid.api` (which imports the models, configs and
data) so a subpackage can make itself callable when it is first imported,
whoever imports it, at no cost.
"""

from __future__ import annotations

import importlib
import types
from typing import Callable

__all__ = ["callable_package"]


def callable_package(module: types.ModuleType, function: Callable | str) -> None:
    """Make ``module`` callable as ``function`` (a callable, or ``"package.module:name"`` imported at the first call).

    The package stays a package (``pendid.identify.Identifier``, ``import pendid.identify.problem``
    and ``monkeypatch.setattr("pendid.identify....")`` keep working); a function of the same name
    in ``pendid`` would be replaced by the package the first time it is imported.
    """
    if isinstance(function, str):
        where, name = function.split(":")

        def call(self, *args, **kwargs):
            return getattr(importlib.import_module(where), name)(*args, **kwargs)

        doc = f"Callable as :func:`{where}.{name}`."
    else:
        def call(self, *args, **kwargs):
            return function(*args, **kwargs)

        doc = function.__doc__
    cls = type(f"CallablePackage_{module.__name__.replace('.', '_')}", (types.ModuleType,),
               {"__call__": call, "__doc__": doc})
    module.__class__ = cls
