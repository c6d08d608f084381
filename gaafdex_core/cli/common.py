"""What the ``gaafdex`` subcommands share: JSON output and NAME=VALUE joint arguments."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from typing import NoReturn

from gaafdex_core.errors import InputError


def print_json(obj: object) -> None:
    """Print ``obj`` as indented JSON."""
    print(json.dumps(obj, indent=2))


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one stderr line (and exit code 2), like
    every other expected failure of the command."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def positive_int(text: str) -> int:
    """An argparse type: an integer ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer ≥ 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer ≥ 1, got {value}")
    return value


def positive_number(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text}")
    return value


def positive_seconds(text: str) -> float:
    """An argparse type: seconds > 0, at most a day."""
    value = positive_number(text)
    if value > 86400:
        raise argparse.ArgumentTypeError(f"expected seconds > 0 (at most 86400), got {text}")
    return value


def device(text: str) -> str:
    """An argparse type: ``cpu`` or ``cuda`` / ``cuda:N``."""
    if text == "cpu" or text == "cuda" or (text.startswith("cuda:") and text[5:].isdigit()):
        return text
    raise argparse.ArgumentTypeError(f"expected cpu, cuda or cuda:N, got {text!r}")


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
