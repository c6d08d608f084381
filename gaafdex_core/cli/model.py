"""``gaafdex train`` and ``gaafdex evaluate``: the model. ``train``'s flags are derived from
:class:`~gaafdex_core.train.TrainConfig`, so their defaults and help live in one place."""

from __future__ import annotations

import argparse
import sys
from dataclasses import MISSING, fields
from pathlib import Path

from gaafdex_core.cli.common import device
from gaafdex_core.data.corrections import DEFAULT_HOLDOUT_EVERY
from gaafdex_core.errors import InputError
from gaafdex_core.io import write_json
from gaafdex_core.metrics import PROTOCOLS
from gaafdex_core.model.config import TrainConfig
from gaafdex_core.taxonomy import GESTURE_FROM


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

    if args.real:
        from gaafdex_core.cli.real import shared_dir
        from gaafdex_core.evaluate_real import evaluate_real, format_real

        real = evaluate_real(Path(args.real), shared_dir(args.shared), args.checkpoint,
                             device=args.device, sources=args.sources,
                             part_memory=args.part_memory, gesture_from=args.gesture_from)
        if args.json:
            write_json(Path(args.json), real)
        print(format_real(real))
        return 0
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


def _rank_world(args: argparse.Namespace) -> tuple[int, int, bool]:
    """The process's shard: torchrun's RANK/WORLD_SIZE, else --shard, else 0/1; and
    whether a process group was started (torchrun)."""
    import os

    from gaafdex_core.batch import parse_shard

    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1:
        import torch.distributed as dist

        if args.shard is not None:
            raise InputError(None, "--shard", "no --shard under torchrun (it shards by rank)",
                             args.shard)
        cuda = args.device.startswith("cuda")
        dist.init_process_group("nccl" if cuda else "gloo")
        return dist.get_rank(), dist.get_world_size(), True
    return (*parse_shard(args.shard), False) if args.shard is not None else (0, 1, False)


def cmd_predict_batch(args: argparse.Namespace) -> int:
    from gaafdex_core.batch import capture_folders, predict_folder
    from gaafdex_core.predict import Predictor
    from gaafdex_core.taxonomy import TASKS, check_task

    if not args.out:
        raise InputError(None, "--out", "the folder of proposals (a batch writes one file per "
                         "capture × task)", None)
    tasks = list(TASKS) if args.tasks in (None, ["all"]) else args.tasks
    for t in tasks:
        check_task(t, field="--tasks")
    captures = capture_folders([Path(c) for c in args.capture])
    rank, world, group = _rank_world(args)
    device = args.device
    if group and device.startswith("cuda"):
        import os

        device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
    predictor = Predictor(args.checkpoint, device=device, backbone_weights=args.backbone_weights,
                          batch_size=8, gesture_from=args.gesture_from,
                          part_memory=args.part_memory, tools=args.tools)
    summary = predict_folder(predictor, captures, tasks, Path(args.out),
                             batch_size=args.batch_size, workers=args.workers,
                             shard=(rank, world), progress=not args.quiet)
    totals = [summary.written, summary.skipped, len(summary.failed), summary.captures]
    if group:
        import torch
        import torch.distributed as dist

        t = torch.tensor(totals, dtype=torch.int64)
        dist.all_reduce(t)
        totals = t.tolist()
        dist.barrier()
        dist.destroy_process_group()
    for key, err in summary.failed.items():
        print(f"failed {key}: {err}", file=sys.stderr)
    if rank == 0:
        print(f"predicted {totals[0]} items, skipped {totals[1]} already done, "
              f"{totals[2]} failed; {totals[3]} captures × {len(tasks)} tasks over {world} "
              f"shard(s); this shard {summary.seconds:.1f} s, {summary.backbone_images} "
              f"backbone images → {args.out}")
        _print_doubtful(Path(args.out))
    return 1 if totals[2] else 0


def _print_doubtful(out: Path, shown: int = 5) -> None:
    """The batch folder's most doubtful proposals (what to review first)."""
    from gaafdex_core.batch import batch_confidences

    found = sorted(batch_confidences(out).items(), key=lambda kv: kv[1][0])
    if not found:
        return
    below = sum(p < 0.5 for _, (p, _) in found)
    print(f"confidence: {below} of {len(found)} proposals below 0.5; most doubtful first "
          "(gaafdex-review --proposals DIR, Queue order):")
    for (cid, task), (p, why) in found[:shown]:
        print(f"  {p:.2f}  {cid} / {task}" + (f"  ({why})" if why else ""))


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
    ev.add_argument("--real", metavar="ANNOTATIONS", help="score on real images annotated by "
                    "looking instead (data/real/annotations.json; docs/real.md)")
    ev.add_argument("--shared", help="--real: the folder its images are under (default "
                    "$GAAFDEX_SHARED)")
    ev.add_argument("--sources", nargs="*", help="--real: only these sources")
    ev.add_argument("--part-memory", metavar="FILE", help="--real: with this part memory "
                    "(gaafdex real memory; ours, docs/real.md)")
    ev.add_argument("--gesture-from", default=GESTURE_FROM[0], choices=GESTURE_FROM,
                    help="--real: the heads' gesture (default) | tool (ours: the gesture of "
                    "the tool classifier's likeliest tool of the task)")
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
