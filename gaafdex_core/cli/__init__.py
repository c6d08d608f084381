"""The ``gaafdex`` command: capture import/info, the hand, the gestures, grasp proposals, the
model (train, evaluate, predict), synthetic data, and execution on the hand (a simulated
hand, FAFM closing, the arm's target).

Bad input ends the command with one line on stderr naming the file and field, and exit
code 2; nothing else is printed.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from gaafdex_core.cli import data, grasp, model, real, robot, tools
from gaafdex_core.cli.common import OneLineParser
from gaafdex_core.errors import InputError
from gaafdex_core.robot.inspire import HandError


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``gaafdex`` and its subcommands."""
    summary = (__doc__ or "").split("\n\n")[0].replace("\n", " ")
    p = OneLineParser(prog="gaafdex", description=summary)
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    for module in (data, grasp, model, real, robot, tools):
        module.add_parsers(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``gaafdex``; bad input gives one stderr line and exit code 2."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (InputError, HandError) as err:
        print(f"gaafdex: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # writing an output (read-only folder, disk full, a folder …)
        where = f"{err.filename}: " if err.filename else ""
        print(f"gaafdex: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
