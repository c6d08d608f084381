"""What the ``gaafdex`` subcommands share: JSON output and NAME=VALUE joint arguments."""

from __future__ import annotations

import json
from collections.abc import Sequence

from gaafdex_core.errors import InputError


def print_json(obj: object) -> None:
    """Print ``obj`` as indented JSON."""
    print(json.dumps(obj, indent=2))


def parse_joints(items: Sequence[str]) -> dict[str, float]:
    """``NAME=RADIANS`` arguments as a joint mapping."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise InputError(None, "--joints", "NAME=RADIANS pairs", item)
        try:
            out[name] = float(value)
        except ValueError:
            raise InputError(None, f"joint {name}", "a number (radians)", value) from None
    return out
