"""``gaafdex real check | sheet | corrections | memory | exo``: the real images annotated by
looking (``data/real/annotations.json``), checked field by field, drawn as a contact sheet,
written as corrections for ``gaafdex train --corrections``, and remembered as a part memory
for ``gaafdex predict --part-memory``; and the real exocentric photos
(``data/real/exocentric.json``) written into a training set's exocentric split."""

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


def select_images(images: list, annotations: Path, sources: list[str] | None,
                  ids: list[str] | None) -> list:
    """The images of ``sources`` (all when None) and, when given, of ``ids`` (each one known)."""
    for field, wanted, have in (("--sources", sources, {im.source for im in images}),
                                ("--images", ids, {im.id for im in images})):
        unknown = sorted(set(wanted or ()) - have)
        if unknown:
            raise InputError(annotations, field, f"values among {', '.join(sorted(have))}",
                             ", ".join(unknown))
    return [im for im in images if (not sources or im.source in sources)
            and (not ids or im.id in ids)]


def cmd_real_corrections(args: argparse.Namespace) -> int:
    from gaafdex_core.data.real import labelled_crops, load_real_annotations
    from gaafdex_core.export import export_labelled

    shared = shared_dir(args.shared)
    images = select_images(load_real_annotations(Path(args.annotations), shared),
                           Path(args.annotations), args.sources, args.images)
    out = export_labelled(labelled_crops(images, shared), Path(args.out))
    print(f"{out['parquet']}: {out['rows']} corrections from {len(images)} images "
          f"(gaafdex train --corrections {args.out} --init CKPT …)")
    return 0


def cmd_real_memory(args: argparse.Namespace) -> int:
    from gaafdex_core.data.real import load_real_annotations, real_memory
    from gaafdex_core.model.backbone import load_backbone
    from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT, load_checkpoint

    shared = shared_dir(args.shared)
    images = select_images(load_real_annotations(Path(args.annotations), shared),
                           Path(args.annotations), args.sources, args.images)
    name = load_checkpoint(args.checkpoint or DEMO_CHECKPOINT).backbone
    synthetic = []
    if args.synthetic:
        from gaafdex_core.data.synth.part_crops import synthetic_part_crops
        from gaafdex_core.data.synth.scanned import load_scan

        for scan in args.scans:  # a bad YAML stops here, before anything is rendered
            load_scan(scan)
        synthetic = synthetic_part_crops(args.synthetic, scans=args.scans)
    memory = real_memory(images, shared, load_backbone(name, args.backbone_weights), name,
                         synthetic=synthetic, device=args.device)
    path = memory.save(Path(args.out))
    print(f"{path}: {memory.exemplars} exemplars ({len(synthetic)} synthetic) of "
          f"{len(memory.parts)} tool × task pairs from {len(images)} images (gaafdex predict "
          f"… --part-memory {args.out})")
    return 0


def cmd_real_exo(args: argparse.Namespace) -> int:
    from gaafdex_core.data.real_exo import load_real_exocentric, write_exocentric

    shared = shared_dir(args.shared)
    photos = load_real_exocentric(Path(args.photos), shared)
    n, found = write_exocentric(photos, shared, Path(args.out), landmarks=not args.no_landmarks)
    hands = "" if args.no_landmarks else f", MediaPipe found the hand in {found}"
    print(f"{args.out}: {n} real exocentric photos written{hands} (gaafdex train --data "
          f"{args.out} …)")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """The subcommands of this module."""
    from gaafdex_core.cli.common import device, positive_int

    real = sub.add_parser("real", help="the real images annotated by looking: check, draw")
    real_sub = real.add_subparsers(dest="real_command", required=True)
    check = real_sub.add_parser("check", help="check every field (and, with --shared or "
                                "$GAAFDEX_SHARED, that every image is there at its size)")
    sheet = real_sub.add_parser("sheet", help="a contact sheet of the annotations, to check "
                                "them by eye")
    corr = real_sub.add_parser("corrections", help="every annotated tool × task as a corrected "
                               "record (the tool's crop, the region's dense GT, the pair's "
                               "gesture) in the export layout that gaafdex train "
                               "--corrections reads")
    corr.add_argument("--out", required=True, metavar="DIR", help="the export folder to write")
    memory = real_sub.add_parser("memory", help="a part memory of the annotated tools (ours: "
                                 "gaafdex predict --part-memory; docs/real.md)")
    memory.add_argument("--out", required=True, metavar="FILE.safetensors")
    memory.add_argument("--checkpoint", help="whose backbone (default: the demo checkpoint)")
    memory.add_argument("--backbone-weights", help="for a checkpoint trained on dino_vits16")
    memory.add_argument("--device", default="cpu", type=device, help="cpu | cuda | cuda:N")
    memory.add_argument("--synthetic", type=positive_int, metavar="S",
                        help="also S synthetic crops of each synthetic task–tool pair (ours; "
                        "the shipped memory: 4, with the scanned drill)")
    memory.add_argument("--scans", nargs="+", default=[], metavar="YAML",
                        help="scanned tools among the synthetic crops' tools")
    exo = real_sub.add_parser("exo", help="the real exocentric photos (data/real/exocentric."
                              "json): each one's crop into a dataset's exocentric split, with "
                              "MediaPipe's landmarks beside it (docs/real.md)")
    exo.add_argument("photos", help="e.g. data/real/exocentric.json")
    exo.add_argument("--shared", help="the shared folder (default $GAAFDEX_SHARED)")
    exo.add_argument("--out", required=True, metavar="DATASET",
                     help="the FAH-layout dataset to add them to (made if missing)")
    exo.add_argument("--no-landmarks", action="store_true", help="write the crops only")
    exo.set_defaults(func=cmd_real_exo)
    for p in (corr, memory):
        p.add_argument("--sources", nargs="+", help="only these sources")
        p.add_argument("--images", nargs="+", metavar="ID", help="only these images")
    for p in (check, sheet, corr, memory):
        p.add_argument("annotations", help="e.g. data/real/annotations.json")
        p.add_argument("--shared", help="the shared folder (default $GAAFDEX_SHARED)")
    sheet.add_argument("--out", required=True, metavar="FILE.jpg")
    sheet.add_argument("--columns", type=positive_int, default=4)
    sheet.add_argument("--tile", type=positive_int, default=320, help="tile width, px")
    check.set_defaults(func=cmd_real_check)
    sheet.set_defaults(func=cmd_real_sheet)
    corr.set_defaults(func=cmd_real_corrections)
    memory.set_defaults(func=cmd_real_memory)
