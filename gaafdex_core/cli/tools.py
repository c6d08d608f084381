"""``gaafdex tools check DIR`` and ``gaafdex tools label``: a library of known tools (meshes
and their YAMLs), checked field by field; captures of them registered and written as
corrections (docs/registration.md)."""

from __future__ import annotations

import argparse
from pathlib import Path


def cmd_tools_check(args: argparse.Namespace) -> int:
    from gaafdex_core.known_tools import load_tool_library

    tools = load_tool_library([Path(f) for f in args.folders])
    for t in tools:
        side = float((t.vertices.max(0) - t.vertices.min(0)).max())
        print(f"{t.source}: {t.name} — the {t.tool}, {len(t.triangles)} triangles, "
              f"{100 * side:.1f} cm long; regions {', '.join(sorted(t.regions))}")
    print(f"{' '.join(args.folders)}: {len(tools)} known tools, every one read")
    return 0


def cmd_tools_label(args: argparse.Namespace) -> int:
    from gaafdex_core.capture import import_capture
    from gaafdex_core.export import export_labelled
    from gaafdex_core.known_tools import load_tool_library
    from gaafdex_core.registration import registered_labels

    tools = load_tool_library([Path(f) for f in args.tools])
    items = []
    for c in args.captures:
        found = registered_labels(import_capture(Path(c)), tools)
        print(f"{c}: {len(found)} labelled crops" + ("" if found else " (no trusted fit)"))
        items += found
    out = export_labelled(items, Path(args.out))
    print(f"{out['parquet']}: {out['rows']} corrections (gaafdex train --corrections "
          f"{args.out} --init CKPT …)")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """The subcommands of this module."""
    tools = sub.add_parser("tools", help="known tools (meshes with their functional regions)")
    tools_sub = tools.add_subparsers(dest="tools_command", required=True)
    check = tools_sub.add_parser("check", help="read and check every <tool>.yaml of a folder")
    check.add_argument("folders", nargs="+", help="e.g. benchmarks/scans data/tools")
    check.set_defaults(func=cmd_tools_check)
    label = tools_sub.add_parser("label", help="labels for free: captures of known tools, "
                                 "registered, written as corrections (the export layout)")
    label.add_argument("captures", nargs="+", help="capture folders (or any importable source)")
    label.add_argument("--tools", required=True, nargs="+", metavar="DIR",
                       help="the known tools' folders")
    label.add_argument("--out", required=True, metavar="DIR", help="the export folder to write")
    label.set_defaults(func=cmd_tools_label)
