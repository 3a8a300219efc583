"""``pendid schema [KIND]``: the JSON schema of the config file or of one of its sections (for editors).

Without KIND: the schema of a whole config file (every command section
typed), the one to give an editor (e.g. ``# yaml-language-server:
$schema=pendid-config.schema.json``).  With KIND (``identify``, ``checks``,
``record``, ``diagnose``, ``estimate``, ``swingup``): that section's.
``--all``: one JSON object, kind -> schema.
"""

from __future__ import annotations

import argparse
import json

from pendid.config_check import config_schemas

__all__ = ["run"]


def run(args: argparse.Namespace) -> int:
    schemas = config_schemas()
    print(json.dumps(schemas if args.all else schemas[args.kind or "config"], indent=2))
    return 0
