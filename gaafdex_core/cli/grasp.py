"""``gaafdex hand``, ``gaafdex gestures``, ``gaafdex propose`` and ``gaafdex predict``: the
Inspire hand, its gestures, and grasp proposals from a heatmap or from the model."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from gaafdex_core.cli.common import device, parse_joints, positive_int, print_json
from gaafdex_core.cli.robot import add_hand_sim_parser
from gaafdex_core.errors import InputError
from gaafdex_core.taxonomy import GESTURE_FROM

if TYPE_CHECKING:
    import numpy as np

    from gaafdex_core.capture import RGBDCapture
    from gaafdex_core.hand import InspireHand
    from gaafdex_core.proposal import GraspProposal


def cmd_hand(args: argparse.Namespace) -> int:
    from gaafdex_core.hand import (
        ACTUATED_JOINTS,
        controller_units,
        from_controller,
        get_gesture,
        load_hand,
        open_hand,
    )

    hand = load_hand(Path(args.urdf)) if args.urdf else load_hand()
    if args.from_controller is not None:
        joints = from_controller(hand, args.from_controller)
    elif args.gesture is not None:
        joints = get_gesture(args.gesture).joints
    else:
        joints = dict(open_hand(), **parse_joints(args.joints or []))
    joints = hand.check_actuated(joints, source="--joints")
    tips = {f: T[:3, 3].tolist() for f, T in hand.tip_poses(joints).items()}
    controller = controller_units(hand, joints)
    if args.json:
        print_json({"urdf": str(hand.urdf_path), "joints": joints,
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
        from gaafdex_core.io import write_image
        from gaafdex_core.render import gesture_contact_sheet

        write_image(Path(args.render), gesture_contact_sheet(hand, list(gestures.values())))
        print(f"wrote {args.render}")
        return 0
    if args.json:
        print_json([{"id": g.id, "name": g.name, "description": g.description,
                      "functional_finger": g.functional_finger, "joints": g.joints,
                      "pairs": [list(p) for p in g.pairs]} for g in gestures.values()])
        return 0
    for g in gestures.values():
        pairs = ", ".join(f"{t} {o}" for t, o in g.pairs)
        print(f"{g.id:2d} {g.name:26s} [{g.functional_finger}] {g.description}  ({pairs})")
    return 0


def _write_proposal(args: argparse.Namespace, capture: RGBDCapture, heat: np.ndarray,
                    proposal: GraspProposal, hand: InspireHand | None) -> None:
    """What propose and predict share: --out JSON, --render PNG, and the stdout report."""
    from gaafdex_core.proposal import proposal_json

    if args.out:
        proposal.save(Path(args.out))
    if args.render:
        from gaafdex_core.hand import load_hand
        from gaafdex_core.io import write_image
        from gaafdex_core.render import proposal_overlay

        write_image(Path(args.render), proposal_overlay(capture, heat, proposal,
                                                      hand or load_hand()))
    if args.json:
        print(proposal_json(proposal))
        return
    g = proposal.grasp
    c, T = g.contact_world, g.T_world_hand
    said, scores = proposal.gesture_source, proposal.gesture_scores
    came = (f", the heads' p={scores[g.gesture_id]:.2f}" if said == "heads" and scores
            else ", as given" if said == "given"
            else f", from the {said}" if said not in (None, "heads") else "")
    print(f"{proposal.capture_id} / {proposal.task}: gesture {g.gesture_id} "
          f"({proposal.gesture_name}{came}), {g.functional_finger} fingertip at pixel "
          f"{g.contact_pixel}, world ({c[0]:+.4f}, {c[1]:+.4f}, {c[2]:+.4f}) m; "
          f"wrist at ({T[0][3]:+.4f}, {T[1][3]:+.4f}, {T[2][3]:+.4f}) m"
          + _confidence_words(proposal.confidence))


def _confidence_words(conf: dict | None) -> str:
    """"; confidence 0.82 (weakest: gesture unsure)", or nothing without a calibration."""
    if not conf or conf.get("probability") is None:
        return ""
    why = f" (weakest: {conf['why']})" if conf.get("why") else ""
    return f"; confidence {conf['probability']:.2f}{why}"


def cmd_propose(args: argparse.Namespace) -> int:
    from gaafdex_core.capture import import_capture
    from gaafdex_core.grasp import ContactParams, propose_grasp
    from gaafdex_core.hand import FINGERS, load_hand
    from gaafdex_core.io import read_heatmap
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


def cmd_predict(args: argparse.Namespace) -> int:
    from gaafdex_core.capture import import_capture, is_capture_folder
    from gaafdex_core.objects import Target, find_objects
    from gaafdex_core.predict import Predictor
    from gaafdex_core.taxonomy import check_task, check_tool, gesture_for

    if (args.tasks is not None or len(args.capture) > 1
            or not (is_capture_folder(Path(args.capture[0])) or args.task)):
        from gaafdex_core.cli.model import cmd_predict_batch

        return cmd_predict_batch(args)
    if args.task is None:
        raise InputError(None, "--task", "a task (or --tasks … --out DIR for a folder)", None)
    args.capture = args.capture[0]
    check_task(args.task, field="--task")
    if args.tool is not None:
        check_tool(args.tool, field="--tool")
        if gesture_for(args.task, args.tool) is None:
            raise InputError(None, "--tool", f"a tool that goes with {args.task} (FAH's "
                             "task–tool pairs)", args.tool)
    capture = import_capture(Path(args.capture))
    target, objects = None, None
    if args.box is not None:
        target = Target.from_box(args.box, capture)
    elif args.whole_image:
        target = Target()
    else:
        objects = find_objects(capture)
        if args.object is not None:
            target = Target.of(objects.get(args.object, source=capture.source))
    predictor = Predictor(args.checkpoint, device=args.device,
                          backbone_weights=args.backbone_weights, choose_by=args.choose_by,
                          gesture_from=args.gesture_from, part_memory=args.part_memory,
                          tools=args.tools)
    tool = args.tool  # default: the capture's own, when it goes with the task
    if tool is None and capture.tool and gesture_for(args.task, capture.tool) is not None:
        tool = capture.tool
    proposal, maps = predictor.predict(capture, args.task, target=target, objects=objects,
                                       tool=tool)
    if args.heatmap_out:
        from gaafdex_core.io import write_heatmap

        write_heatmap(Path(args.heatmap_out), maps["fine"])
    _write_proposal(args, capture, maps["fine"], proposal, None)
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """The subcommands of this module."""
    hand = sub.add_parser("hand", help="joints, limits, fingertip FK and controller units")
    hand.add_argument("--urdf", help="another URDF with the Inspire joint names")
    g = hand.add_mutually_exclusive_group()
    g.add_argument("--gesture", help="pose the hand in this gesture id")
    g.add_argument("--joints", nargs="*", metavar="NAME=RAD", help="actuated joint values")
    g.add_argument("--from-controller", nargs=6, type=float, metavar="V",
                   help="controller values: little ring middle index thumb-bend thumb-rotation")
    hand.add_argument("--json", action="store_true")
    hand.set_defaults(func=cmd_hand)
    add_hand_sim_parser(hand.add_subparsers(dest="hand_command", parser_class=type(hand)))

    ges = sub.add_parser("gestures", help="list the 14 coarse gestures, or draw them")
    ges.add_argument("--file", help="another gesture catalogue (YAML)")
    ges.add_argument("--render", metavar="FILE.png", help="write a contact sheet of all 14")
    ges.add_argument("--json", action="store_true")
    ges.set_defaults(func=cmd_gestures)

    pr = sub.add_parser("predict", help="heatmap, gesture and grasp for a capture and task; "
                        "or every capture × task of folders (--tasks, --out DIR)")
    pr.add_argument("capture", nargs="+", help="a capture (any importable source); for a "
                    "batch, capture folders or folders of them")
    pr.add_argument("--task", help="the task (one capture)")
    pr.add_argument("--tasks", nargs="+", metavar="T", help="batch: 'all' or tasks")
    pr.add_argument("--batch-size", type=positive_int, default=4,
                    help="batch: captures (and their object crops) per backbone batch")
    pr.add_argument("--workers", type=positive_int, default=1,
                    help="batch: post-processing threads")
    pr.add_argument("--shard", metavar="K/N", help="batch: this run's share (captures i "
                    "with i mod N = K); under torchrun, RANK/WORLD_SIZE instead")
    pr.add_argument("--quiet", action="store_true", help="batch: no progress bar")
    which = pr.add_mutually_exclusive_group()
    which.add_argument("--object", type=int, metavar="ID",
                       help="the object candidate to work on (gaafdex objects); default: "
                       "every candidate is scored for the task and the best chosen")
    which.add_argument("--box", type=int, nargs=4, metavar=("U0", "V0", "U1", "V1"),
                       help="work on this box (pixels, end exclusive)")
    which.add_argument("--whole-image", action="store_true",
                       help="run on the whole image, without objects")
    pr.add_argument("--tool", help="the tool (FAH name): fixes the gesture through the "
                    "task–tool table, and with no object named chooses the candidate most "
                    "likely to be it; default the capture's, else the model's gesture")
    pr.add_argument("--choose-by", default="tool", choices=("tool", "tool-alone", "task"),
                    help="with no object named but a tool: tool (default, ours: P(tool) of the "
                    "checkpoint's tool classifier, <stem>.tools.json, when it has one, × the "
                    "task score) | tool-alone (P(tool)) | task (the heads' task score on each "
                    "candidate's crop)")
    pr.add_argument("--gesture-from", default=GESTURE_FROM[0], choices=GESTURE_FROM,
                    help="with no tool named (nor the capture's): the heads' gesture (default, "
                    "the paper's) | tool (ours: the gesture of the tool classifier's likeliest "
                    "tool of the task on the chosen object; docs/real.md)")
    pr.add_argument("--tools", metavar="DIR", nargs="+", help="known tools' folders (gaafdex "
                    "tools check): each fitted to the candidates; a trusted fit chooses the "
                    "object and draws the part (docs/registration.md)")
    pr.add_argument("--part-memory", metavar="FILE", help="ours: where this memory (gaafdex "
                    "real memory) holds the tool and task, its map instead of the heads'")
    pr.add_argument("--checkpoint", help="default: the demo checkpoint")
    pr.add_argument("--backbone-weights", help="for a checkpoint trained on dino_vits16")
    pr.add_argument("--device", default="cpu", type=device, help="cpu | cuda | cuda:N")
    pr.add_argument("--out", help="also write the proposal JSON here (batch: the folder of "
                    "proposals)")
    pr.add_argument("--heatmap-out", metavar="FILE.png", help="write the fine heatmap")
    pr.add_argument("--render", metavar="FILE.png",
                    help="draw the heatmap, the contact and the posed hand over the image")
    pr.add_argument("--json", action="store_true")
    pr.set_defaults(func=cmd_predict)

    pro = sub.add_parser("propose", help="a grasp proposal from a capture and a heatmap")
    pro.add_argument("capture", help="capture folder or any importable source")
    pro.add_argument("--task", required=True)
    pro.add_argument("--heatmap", required=True, help="grayscale PNG at the capture's size")
    pro.add_argument("--gesture", help="gesture id (default: the published one for the tool)")
    pro.add_argument("--finger", help="functional finger (default: the gesture's)")
    pro.add_argument("--top-n", type=positive_int, default=50,
                     help="brightest pixels used (default 50)")
    pro.add_argument("--hand-urdf", help="another URDF with the Inspire joint names")
    pro.add_argument("--out", help="also write the proposal JSON here")
    pro.add_argument("--render", metavar="FILE.png",
                     help="draw the heatmap, the contact and the posed hand over the image")
    pro.add_argument("--json", action="store_true")
    pro.set_defaults(func=cmd_propose)
