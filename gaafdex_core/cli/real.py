"""``gaafdex real check`` and ``gaafdex real sheet``: the real images annotated by looking
(``data/real/annotations.json``), checked field by field and drawn as a contact sheet."""

from __future__ import annotations

import argparse
import os
from collections import Counter
from pathlib import Path

from gaafdex_core.errors import InputError


def shared_dir(value: str | None) -> Path:
    """``--shared``, else ``$GAAFDEX_SHARED``: the folder the annotations' files are under."""
    value = value or os.environ.get("GAAFDEX_SHARED")
    if not value:
        raise InputError(None, "--shared", "the shared folder the images are under (or "
                         "$GAAFDEX_SHARED)", "none")
    if not Path(value).is_dir():
        raise InputError(value, "--shared", "an existing folder", "no such folder")
    return Path(value)


def cmd_real_check(args: argparse.Namespace) -> int:
    from gaafdex_core.data.real import cases, load_real_annotations

    shared = shared_dir(args.shared) if args.shared or os.environ.get("GAAFDEX_SHARED") \
        else None
    images = load_real_annotations(Path(args.annotations), shared)
    rows = list(cases(images))
    tools = Counter(obj.tool for _, obj, _ in rows)
    sources = Counter(im.source for im in images)
    print(f"{args.annotations}: {len(images)} images, "
          f"{sum(len(im.objects) for im in images)} tools, {len(rows)} tool × task cases"
          + ("" if shared is None else f"; every image found under {shared}"))
    print("sources: " + ", ".join(f"{s} {n}" for s, n in sorted(sources.items())))
    print("cases per tool: " + ", ".join(f"{t} {n}" for t, n in sorted(tools.items())))
    return 0


def cmd_real_sheet(args: argparse.Namespace) -> int:
    from gaafdex_core.data.real import contact_sheet, load_real_annotations
    from gaafdex_core.io import write_image

    shared = shared_dir(args.shared)
    images = load_real_annotations(Path(args.annotations), shared)
    write_image(Path(args.out), contact_sheet(images, shared, columns=args.columns,
                                              tile=args.tile))
    print(f"{args.out}: {len(images)} images")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """The subcommands of this module."""
    from gaafdex_core.cli.common import positive_int

    real = sub.add_parser("real", help="the real images annotated by looking: check, draw")
    real_sub = real.add_subparsers(dest="real_command", required=True)
    check = real_sub.add_parser("check", help="check every field (and, with --shared or "
                                "$GAAFDEX_SHARED, that every image is there at its size)")
    sheet = real_sub.add_parser("sheet", help="a contact sheet of the annotations, to check "
                                "them by eye")
    for p in (check, sheet):
        p.add_argument("annotations", help="e.g. data/real/annotations.json")
        p.add_argument("--shared", help="the shared folder (default $GAAFDEX_SHARED)")
    sheet.add_argument("--out", required=True, metavar="FILE.jpg")
    sheet.add_argument("--columns", type=positive_int, default=4)
    sheet.add_argument("--tile", type=positive_int, default=320, help="tile width, px")
    check.set_defaults(func=cmd_real_check)
    sheet.set_defaults(func=cmd_real_sheet)
