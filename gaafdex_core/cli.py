"""The ``gaafdex`` command: capture import/info, the hand, the gestures, and grasp proposals.

Bad input ends the command with one line on stderr naming the file and field, and exit
code 2; nothing else is printed.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from gaafdex_core.errors import InputError


def _print_json(obj: object) -> None:
    print(json.dumps(obj, indent=2))


def _parse_joints(items: Sequence[str]) -> dict[str, float]:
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


# ---------------------------------------------------------------------------- capture


def cmd_capture_import(args: argparse.Namespace) -> int:
    from gaafdex_core.capture import RGBDCapture, capture_info, import_capture, save_capture

    tum = {k: getattr(args, k) for k in ("fx", "fy", "cx", "cy") if getattr(args, k) is not None}
    cap = import_capture(Path(args.src), frame=args.frame, tum_intrinsics=tum or None)
    if args.tool is not None or args.tasks:
        cap = RGBDCapture(cap.color, cap.depth_m, cap.intrinsics, cap.T_world_camera,
                          args.tool if args.tool is not None else cap.tool,
                          tuple(args.tasks) if args.tasks else cap.tasks,
                          capture_id=cap.capture_id, source=cap.source)
    out = save_capture(cap, Path(args.out))
    info = capture_info(cap)
    print(f"wrote {out} ({info['width']}×{info['height']}, "
          f"{100 * info['valid_depth_fraction']:.1f}% valid depth)")
    return 0


def cmd_capture_info(args: argparse.Namespace) -> int:
    from gaafdex_core.capture import capture_info, import_capture

    info = capture_info(import_capture(Path(args.src), frame=args.frame))
    if args.json:
        _print_json(info)
        return 0
    print(f"{info['capture_id']}: {info['width']}×{info['height']}, fx {info['fx']:.3f} "
          f"fy {info['fy']:.3f} cx {info['cx']:.3f} cy {info['cy']:.3f}")
    if info["depth_min_m"] is None:
        print("valid depth 0.0%")
    else:
        print(f"valid depth {100 * info['valid_depth_fraction']:.1f}%, "
              f"{info['depth_min_m']:.3f}–{info['depth_max_m']:.3f} m "
              f"(median {info['depth_median_m']:.3f} m)")
    if info["tool"] or info["tasks"]:
        print(f"tool {info['tool']}, tasks {', '.join(info['tasks'])}")
    return 0


# ---------------------------------------------------------------------------- hand, gestures


def cmd_hand(args: argparse.Namespace) -> int:
    from gaafdex_core.hand import (
        ACTUATED_JOINTS,
        CONTROLLER_CHANNELS,
        from_controller,
        get_gesture,
        load_hand,
        open_hand,
        to_controller,
    )

    hand = load_hand(Path(args.urdf)) if args.urdf else load_hand()
    if args.from_controller is not None:
        joints = from_controller(hand, args.from_controller)
    elif args.gesture is not None:
        joints = get_gesture(args.gesture).joints
    else:
        joints = dict(open_hand(), **_parse_joints(args.joints or []))
    joints = hand.check_actuated(joints, source="--joints")
    tips = {f: T[:3, 3].tolist() for f, T in hand.tip_poses(joints).items()}
    controller = dict(zip([c for c, _ in CONTROLLER_CHANNELS], to_controller(hand, joints),
                          strict=True))
    if args.json:
        _print_json({"urdf": str(hand.urdf_path), "joints": joints,
                     "limits": {n: hand.limits(n) for n in ACTUATED_JOINTS},
                     "tips_hand_frame": tips, "controller": controller})
        return 0
    print(f"URDF {hand.urdf_path}")
    for name in ACTUATED_JOINTS:
        lo, hi = hand.limits(name)
        print(f"  {name:32s} {joints[name]:7.4f} rad  (limits {lo:g}…{hi:g})")
    print("fingertips in R_hand_base_link (m):")
    for finger, p in tips.items():
        print(f"  {finger:7s} {p[0]:+.4f} {p[1]:+.4f} {p[2]:+.4f}")
    print("controller (0…1000, 1000 = open): " +
          ", ".join(f"{k} {v}" for k, v in controller.items()))
    return 0


def cmd_gestures(args: argparse.Namespace) -> int:
    from gaafdex_core.hand import load_gestures, load_hand

    hand = load_hand()
    gestures = load_gestures(Path(args.file), hand) if args.file else load_gestures(hand=hand)
    if args.render:
        from gaafdex_core.capture import write_png
        from gaafdex_core.render import gesture_contact_sheet

        write_png(Path(args.render), gesture_contact_sheet(hand, list(gestures.values())))
        print(f"wrote {args.render}")
        return 0
    if args.json:
        _print_json([{"id": g.id, "name": g.name, "description": g.description,
                      "functional_finger": g.functional_finger, "joints": g.joints,
                      "pairs": [list(p) for p in g.pairs]} for g in gestures.values()])
        return 0
    for g in gestures.values():
        pairs = ", ".join(f"{t} {o}" for t, o in g.pairs)
        print(f"{g.id:2d} {g.name:26s} [{g.functional_finger}] {g.description}  ({pairs})")
    return 0


# ---------------------------------------------------------------------------- propose


def _write_proposal(args: argparse.Namespace, capture, heat, proposal, hand) -> None:
    """What propose and predict share: --out JSON, --render PNG, and the stdout report."""
    from gaafdex_core.grasp import proposal_json

    if args.out:
        proposal.save(Path(args.out))
    if args.render:
        from gaafdex_core.capture import write_png
        from gaafdex_core.hand import load_hand
        from gaafdex_core.render import proposal_overlay

        write_png(Path(args.render), proposal_overlay(capture, heat, proposal,
                                                      hand or load_hand()))
    if args.json:
        print(proposal_json(proposal))
        return
    c, T = proposal.contact_world, proposal.T_world_hand
    p = f", p={max(proposal.gesture_scores):.2f}" if proposal.gesture_scores else ""
    print(f"{proposal.capture_id} / {proposal.task}: gesture {proposal.gesture_id} "
          f"({proposal.gesture_name}{p}), {proposal.functional_finger} fingertip at pixel "
          f"{proposal.contact_pixel}, world ({c[0]:+.4f}, {c[1]:+.4f}, {c[2]:+.4f}) m; "
          f"wrist at ({T[0][3]:+.4f}, {T[1][3]:+.4f}, {T[2][3]:+.4f}) m")


def cmd_propose(args: argparse.Namespace) -> int:
    from gaafdex_core.capture import import_capture
    from gaafdex_core.grasp import ContactParams, propose_grasp, read_heatmap
    from gaafdex_core.hand import FINGERS, load_hand
    from gaafdex_core.taxonomy import check_gesture_id, check_task

    check_task(args.task, field="--task")
    if args.gesture is not None:
        check_gesture_id(args.gesture, field="--gesture")
    if args.finger is not None and args.finger not in FINGERS:
        raise InputError(None, "--finger", f"one of {', '.join(FINGERS)}", args.finger)
    capture = import_capture(Path(args.capture))
    heat = read_heatmap(Path(args.heatmap), size=(capture.width, capture.height))
    hand = load_hand(Path(args.hand_urdf)) if args.hand_urdf else load_hand()
    proposal = propose_grasp(capture, heat, args.task, gesture_id=args.gesture,
                             finger=args.finger, hand=hand,
                             params=ContactParams(top_n=args.top_n), source=args.heatmap)
    _write_proposal(args, capture, heat, proposal, hand)
    return 0


# ---------------------------------------------------------------------------- synth


def cmd_synth_dataset(args: argparse.Namespace) -> int:
    from gaafdex_core.data.synth.dataset import generate_dataset, parse_pairs

    manifest = generate_dataset(Path(args.out), per_pair=args.per_pair, seed=args.seed,
                                pairs=parse_pairs(args.pairs), splits=args.splits,
                                workers=args.workers,
                                progress=not args.quiet)
    print(f"wrote {manifest['images']} images for {len(manifest['pairs'])} task–tool pairs "
          f"to {args.out}")
    return 0


def cmd_synth_preview(args: argparse.Namespace) -> int:
    from gaafdex_core.capture import write_image
    from gaafdex_core.data.synth.dataset import preview_sheet

    write_image(Path(args.out), preview_sheet(Path(args.dataset)))
    print(f"wrote {args.out}")
    return 0


def cmd_synth_scenes(args: argparse.Namespace) -> int:
    from gaafdex_core.data.synth.dataset import generate_scenes

    folders = generate_scenes(Path(args.out), seed=args.seed)
    print(f"wrote {len(folders)} captures to {args.out}")
    return 0


# ---------------------------------------------------------------------------- the model


def cmd_train(args: argparse.Namespace) -> int:
    from gaafdex_core.train import TrainConfig, train

    cfg = TrainConfig(data=args.data, out=args.out, backbone=args.backbone,
                      backbone_weights=args.backbone_weights, image_size=args.image_size,
                      epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                      seed=args.seed, device=args.device, cache=args.cache,
                      bf16=not args.fp32, width=args.width, progress=not args.quiet,
                      corrections=args.corrections, correction_weight=args.correction_weight,
                      holdout_every=args.holdout_every)
    if args.corrections and not args.init:
        raise InputError(None, "--init", "the checkpoint to fine-tune (with --corrections)",
                         "none")
    entry = train(cfg, resume=args.resume, init=args.init)
    if entry:
        m = entry["test"]
        print(f"done: epoch {entry['epoch'] + 1}, test KLD {m['KLD']:.3f} SIM {m['SIM']:.3f} "
              f"NSS {m['NSS']:.3f}; checkpoints in {args.out}")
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
            from gaafdex_core.capture import write_json

            write_json(Path(args.json), result)
        print(format_corrections(result))
        return 0
    if not args.data:
        raise InputError(None, "--data", "a dataset folder (or --corrections REVIEW_DIR)", "none")
    result = evaluate(args.data, args.checkpoint, device=args.device, grid_png=args.grid,
                      progress=not args.quiet)
    if args.json:
        from gaafdex_core.capture import write_json

        write_json(Path(args.json), result)
    print(format_table(result))
    return 0


def cmd_predict(args: argparse.Namespace) -> int:
    from gaafdex_core.capture import import_capture
    from gaafdex_core.predict import Predictor
    from gaafdex_core.taxonomy import check_task

    check_task(args.task, field="--task")
    capture = import_capture(Path(args.capture))
    predictor = Predictor(args.checkpoint, device=args.device,
                          backbone_weights=args.backbone_weights)
    proposal, maps = predictor.predict(capture, args.task)
    if args.heatmap_out:
        import numpy as np

        from gaafdex_core.capture import write_png

        write_png(Path(args.heatmap_out), np.round(maps["fine"] * 255).astype("uint8"))
    _write_proposal(args, capture, maps["fine"], proposal, None)
    return 0


def cmd_landmarks(args: argparse.Namespace) -> int:
    from gaafdex_core.landmarks import write_dataset_landmarks

    n, found = write_dataset_landmarks(Path(args.dataset), overwrite=args.overwrite)
    print(f"{found} of {n} exocentric images have a hand; landmarks written beside them")
    return 0


# ---------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``gaafdex`` and its subcommands."""
    p = argparse.ArgumentParser(prog="gaafdex", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    cap = sub.add_parser("capture", help="import RGB-D captures and describe them")
    cap_sub = cap.add_subparsers(dest="capture_command", required=True)
    imp = cap_sub.add_parser("import", help="convert any supported source to a capture folder")
    imp.add_argument("src", help="capture folder, GraspNet/RealSense/TUM folder or .npz file")
    imp.add_argument("--out", required=True, help="the capture folder to write")
    imp.add_argument("--frame", type=int, default=0, help="frame of a multi-frame source")
    for k in ("fx", "fy", "cx", "cy"):
        imp.add_argument(f"--{k}", type=float, help=f"TUM only: override the default {k}")
    imp.add_argument("--tool", help="the tool shown (FAH name)")
    imp.add_argument("--tasks", nargs="*", help="the tasks that apply (FAH names)")
    imp.set_defaults(func=cmd_capture_import)
    info = cap_sub.add_parser("info", help="size, intrinsics, valid depth, depth range")
    info.add_argument("src")
    info.add_argument("--frame", type=int, default=0)
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=cmd_capture_info)

    hand = sub.add_parser("hand", help="joints, limits, fingertip FK and controller units")
    hand.add_argument("--urdf", help="another URDF with the Inspire joint names")
    g = hand.add_mutually_exclusive_group()
    g.add_argument("--gesture", help="pose the hand in this gesture id")
    g.add_argument("--joints", nargs="*", metavar="NAME=RAD", help="actuated joint values")
    g.add_argument("--from-controller", nargs=6, type=float, metavar="V",
                   help="controller values: little ring middle index thumb-bend thumb-rotation")
    hand.add_argument("--json", action="store_true")
    hand.set_defaults(func=cmd_hand)

    ges = sub.add_parser("gestures", help="list the 14 coarse gestures, or draw them")
    ges.add_argument("--file", help="another gesture catalogue (YAML)")
    ges.add_argument("--render", metavar="FILE.png", help="write a contact sheet of all 14")
    ges.add_argument("--json", action="store_true")
    ges.set_defaults(func=cmd_gestures)

    syn = sub.add_parser("synth", help="synthetic FAH-style data with known ground truth")
    syn_sub = syn.add_subparsers(dest="synth_command", required=True)
    ds = syn_sub.add_parser("dataset", help="write an FAH/AGD20K-layout dataset")
    ds.add_argument("--out", required=True)
    ds.add_argument("--per-pair", type=int, default=40,
                    help="exocentric and egocentric images per task–tool pair (test: half)")
    ds.add_argument("--seed", type=int, default=0)
    ds.add_argument("--pairs", nargs="*", metavar="TASK/TOOL", help="only these pairs")
    ds.add_argument("--splits", nargs="*", default=["exocentric", "egocentric", "test"],
                    help="which parts to write (default: all three)")
    ds.add_argument("--workers", type=int, help="processes (default: up to 2)")
    ds.add_argument("--quiet", action="store_true", help="no progress bar")
    ds.set_defaults(func=cmd_synth_dataset)
    pv = syn_sub.add_parser("preview", help="a contact sheet of a synthetic dataset")
    pv.add_argument("dataset")
    pv.add_argument("--out", required=True, metavar="FILE.png|FILE.jpg")
    pv.set_defaults(func=cmd_synth_preview)
    sc = syn_sub.add_parser("scenes", help="write the RGB-D sample scenes")
    sc.add_argument("--out", required=True)
    sc.add_argument("--seed", type=int, default=0)
    sc.set_defaults(func=cmd_synth_scenes)

    tr = sub.add_parser("train", help="train GAAF-Dex's heads on an FAH-layout dataset")
    tr.add_argument("--data", required=True)
    tr.add_argument("--out", required=True, help="the run folder (checkpoints, log)")
    tr.add_argument("--backbone", default="dinov2_vits14", help="dinov2_vits14 | dino_vits16")
    tr.add_argument("--backbone-weights", help="dino_vits16: the official checkpoint file")
    tr.add_argument("--image-size", type=int, default=224)
    tr.add_argument("--epochs", type=int, default=8)
    tr.add_argument("--batch-size", type=int, default=8)
    tr.add_argument("--lr", type=float, default=5e-4)
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--device", default="cpu", help="cpu | cuda")
    tr.add_argument("--cache", help="feature cache folder (default ~/.cache/gaafdex/features)")
    tr.add_argument("--width", type=int, default=128, help="the heads' conv width")
    tr.add_argument("--fp32", action="store_true", help="no bf16 autocast for the heads")
    tr.add_argument("--resume", action="store_true", help="continue the run in --out")
    tr.add_argument("--init", help="start from this checkpoint's heads")
    tr.add_argument("--corrections", metavar="REVIEW_DIR",
                    help="fine-tune on a review export too (needs --init)")
    tr.add_argument("--correction-weight", type=float, default=1.0,
                    help="weight of the corrected-heatmap KLD and gesture losses")
    tr.add_argument("--holdout-every", type=int, default=3,
                    help="hold out every N-th correction per task × tool (0: none)")
    tr.add_argument("--quiet", action="store_true")
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser("evaluate", help="KLD/SIM/NSS, baselines, gesture accuracy, latency")
    ev.add_argument("--data", help="an FAH-layout dataset (its test split)")
    ev.add_argument("--corrections", metavar="REVIEW_DIR",
                    help="score on a review export's held-out part instead")
    ev.add_argument("--holdout-every", type=int, default=3)
    ev.add_argument("--part", default="held-out", help="held-out | train | all")
    ev.add_argument("--checkpoint", help="default: the demo checkpoint")
    ev.add_argument("--device", default="cpu")
    ev.add_argument("--json", metavar="FILE", help="also write the result as JSON")
    ev.add_argument("--grid", metavar="FILE.png", help="write a grid of heatmap overlays")
    ev.add_argument("--quiet", action="store_true")
    ev.set_defaults(func=cmd_evaluate)

    pr = sub.add_parser("predict", help="heatmap, gesture and grasp for a capture and task")
    pr.add_argument("capture")
    pr.add_argument("--task", required=True)
    pr.add_argument("--checkpoint", help="default: the demo checkpoint")
    pr.add_argument("--backbone-weights", help="for a checkpoint trained on dino_vits16")
    pr.add_argument("--device", default="cpu")
    pr.add_argument("--out", help="also write the proposal JSON here")
    pr.add_argument("--heatmap-out", metavar="FILE.png", help="write the fine heatmap")
    pr.add_argument("--render", metavar="FILE.png",
                    help="draw the heatmap, the contact and the posed hand over the image")
    pr.add_argument("--json", action="store_true")
    pr.set_defaults(func=cmd_predict)

    lm = sub.add_parser("landmarks", help="MediaPipe hand landmarks beside every exocentric "
                        "image ([hands] extra)")
    lm.add_argument("dataset")
    lm.add_argument("--overwrite", action="store_true")
    lm.set_defaults(func=cmd_landmarks)

    pro = sub.add_parser("propose", help="a grasp proposal from a capture and a heatmap")
    pro.add_argument("capture", help="capture folder or any importable source")
    pro.add_argument("--task", required=True)
    pro.add_argument("--heatmap", required=True, help="grayscale PNG at the capture's size")
    pro.add_argument("--gesture", help="gesture id (default: the published one for the tool)")
    pro.add_argument("--finger", help="functional finger (default: the gesture's)")
    pro.add_argument("--top-n", type=int, default=50, help="brightest pixels used (default 50)")
    pro.add_argument("--hand-urdf", help="another URDF with the Inspire joint names")
    pro.add_argument("--out", help="also write the proposal JSON here")
    pro.add_argument("--render", metavar="FILE.png",
                     help="draw the heatmap, the contact and the posed hand over the image")
    pro.add_argument("--json", action="store_true")
    pro.set_defaults(func=cmd_propose)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``gaafdex``; bad input gives one stderr line and exit code 2."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as err:
        print(f"gaafdex: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
