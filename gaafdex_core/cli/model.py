"""``gaafdex train`` and ``gaafdex evaluate``: the model. ``train``'s flags are derived from
:class:`~gaafdex_core.train.TrainConfig`, so their defaults and help live in one place."""

from __future__ import annotations

import argparse
from dataclasses import MISSING, fields
from pathlib import Path

from gaafdex_core.cli.common import device
from gaafdex_core.data.corrections import DEFAULT_HOLDOUT_EVERY
from gaafdex_core.errors import InputError
from gaafdex_core.io import write_json
from gaafdex_core.metrics import PROTOCOLS
from gaafdex_core.model.config import TrainConfig


def add_config_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per :class:`TrainConfig` field: its default, help, choices and type."""
    for f in fields(TrainConfig):
        meta = dict(f.metadata)
        flag = meta.get("flag", "--" + f.name.replace("_", "-"))
        if f.default is MISSING:
            parser.add_argument(flag, dest=f.name, required=True, help=meta["help"])
        elif f.type in ("bool", bool):
            parser.add_argument(flag, dest=f.name, help=meta["help"],
                                action="store_false" if f.default else "store_true")
        else:
            kind = {"int": int, "float": float}.get(str(f.type), str)
            default_help = "" if f.default is None else f" (default {f.default})"
            parser.add_argument(flag, dest=f.name, type=kind, default=f.default,
                                choices=meta.get("choices"), metavar=meta.get("metavar"),
                                help=meta["help"] + default_help)


def cmd_train(args: argparse.Namespace) -> int:
    from gaafdex_core.train import train

    cfg = TrainConfig(**{f.name: getattr(args, f.name) for f in fields(TrainConfig)})
    if cfg.corrections and not args.init:
        raise InputError(None, "--init", "the checkpoint to fine-tune (with --corrections)",
                         "none")
    entry = train(cfg, resume=args.resume, init=args.init)
    if entry:
        m = entry["test"]
        print(f"done: epoch {entry['epoch'] + 1}, test KLD {m['KLD']:.3f} SIM {m['SIM']:.3f} "
              f"NSS {m['NSS']:.3f}; checkpoints in {cfg.out}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from gaafdex_core.evaluate import (
        evaluate,
        evaluate_corrections,
        format_corrections,
        format_table,
    )

    if args.corrections:
        result = evaluate_corrections(args.corrections, args.checkpoint, device=args.device,
                                      holdout_every=args.holdout_every, part=args.part,
                                      quiet=args.quiet)
        if args.json:
            write_json(Path(args.json), result)
        print(format_corrections(result))
        return 0
    if not args.data:
        raise InputError(None, "--data", "a dataset folder (or --corrections REVIEW_DIR)", "none")
    result = evaluate(args.data, args.checkpoint, device=args.device, grid_png=args.grid,
                      progress=not args.quiet, protocol=args.protocol)
    if args.json:
        write_json(Path(args.json), result)
    print(format_table(result))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """The subcommands of this module."""
    tr = sub.add_parser("train", help="train GAAF-Dex's heads on an FAH-layout dataset")
    add_config_flags(tr)
    tr.add_argument("--resume", action="store_true", help="continue the run in --out")
    tr.add_argument("--init", help="start from this checkpoint's heads")
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser("evaluate", help="KLD/SIM/NSS, baselines, gesture accuracy, latency")
    ev.add_argument("--data", help="an FAH-layout dataset (its test split)")
    ev.add_argument("--corrections", metavar="REVIEW_DIR",
                    help="score on a review export's held-out part instead")
    ev.add_argument("--holdout-every", type=int, default=DEFAULT_HOLDOUT_EVERY)
    ev.add_argument("--part", default="held-out", help="held-out | train | all")
    ev.add_argument("--checkpoint", help="default: the demo checkpoint")
    ev.add_argument("--device", default="cpu", type=device, help="cpu | cuda | cuda:N")
    ev.add_argument("--json", metavar="FILE", help="also write the result as JSON")
    ev.add_argument("--grid", metavar="FILE.png", help="write a grid of heatmap overlays")
    ev.add_argument("--protocol", default="crop", choices=PROTOCOLS,
                    help="crop: both maps at the model's input size (the published "
                         "evaluation); gt-size: the prediction at the GT's size")
    ev.add_argument("--quiet", action="store_true")
    ev.set_defaults(func=cmd_evaluate)
