"""``gaafdex capture`` (import, info), ``gaafdex objects``, ``gaafdex synth`` (dataset,
preview, scenes) and ``gaafdex landmarks``: getting data in."""

from __future__ import annotations

import argparse
from pathlib import Path

from gaafdex_core.cli.common import positive_int, print_json
from gaafdex_core.errors import InputError


def _bag_args(args: argparse.Namespace) -> dict:
    return {"color_topic": args.color_topic, "depth_topic": args.depth_topic,
            "info_topic": args.info_topic}


def cmd_bag_import(args: argparse.Namespace) -> int:
    from gaafdex_core.capture.bag_import import import_bag

    if args.max_dt is not None and not args.max_dt > 0:
        raise InputError(None, "--max-dt", "a positive number of seconds", args.max_dt)
    folders, notes = import_bag(Path(args.src), Path(args.out), **_bag_args(args),
                                every=args.every, at=args.at, max_dt=args.max_dt,
                                world_frame=args.world_frame)
    for note in notes:
        print(f"note: {note}")
    print(f"wrote {len(folders)} capture folders under {args.out}")
    return 0


def cmd_capture_import(args: argparse.Namespace) -> int:
    from gaafdex_core.capture import RGBDCapture, capture_info, import_capture, save_capture
    from gaafdex_core.capture.bag import is_bag

    if is_bag(Path(args.src)):
        return cmd_bag_import(args)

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


def cmd_bag_info(args: argparse.Namespace) -> int:
    from gaafdex_core.capture.bag import bag_info

    info = bag_info(Path(args.src), color=args.color_topic, depth=args.depth_topic,
                    info=args.info_topic)
    if args.json:
        print_json(info)
        return 0
    print(f"{info['bag']}: ROS {info['ros']}, {info['duration_s']:.2f} s")
    for t in info["topics"]:
        print(f"  {t['topic']:48s} {t['type']:34s} {t['count']:6d}  {t['rate_hz']:6.1f} Hz")
    imp = info["import"]
    if "error" in imp:
        print(f"would not import: {imp['error']}")
    else:
        print(f"would import {imp['frames']} frames: colour {imp['color']} ({imp['color_info']})"
              f", depth {imp['depth']} ({imp['depth_info'] or 'no CameraInfo'})")
    return 0


def cmd_capture_info(args: argparse.Namespace) -> int:
    from gaafdex_core.capture import capture_info, import_capture
    from gaafdex_core.capture.bag import is_bag

    if is_bag(Path(args.src)):
        return cmd_bag_info(args)

    info = capture_info(import_capture(Path(args.src), frame=args.frame))
    if args.json:
        print_json(info)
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


def cmd_synth_dataset(args: argparse.Namespace) -> int:
    from gaafdex_core.data.synth.dataset import generate_dataset, parse_pairs

    manifest = generate_dataset(Path(args.out), per_pair=args.per_pair, seed=args.seed,
                                pairs=parse_pairs(args.pairs), splits=args.splits,
                                workers=args.workers, progress=not args.quiet,
                                clutter=tuple(args.clutter), scans=args.scans or (),
                                look=args.look, exo_max_hidden=args.exo_max_hidden)
    print(f"wrote {manifest['images']} images for {len(manifest['pairs'])} task–tool pairs "
          f"to {args.out}")
    return 0


def cmd_synth_negatives(args: argparse.Namespace) -> int:
    from gaafdex_core.data.synth.negatives import generate_negatives

    manifest = generate_negatives(Path(args.out), count=args.count, seed=args.seed,
                                  clutter=tuple(args.clutter), look=args.look,
                                  progress=not args.quiet)
    print(f"wrote {len(manifest['crops'])} negative crops from {manifest['scenes']} scenes "
          f"to {args.out}")
    return 0


def cmd_synth_preview(args: argparse.Namespace) -> int:
    from gaafdex_core.data.synth.dataset import preview_sheet
    from gaafdex_core.io import write_image

    write_image(Path(args.out), preview_sheet(Path(args.dataset)))
    print(f"wrote {args.out}")
    return 0


def cmd_synth_scenes(args: argparse.Namespace) -> int:
    from gaafdex_core.data.synth.dataset import SCENES, generate_scenes, tool_scenes

    folders = generate_scenes(Path(args.out), seed=args.seed,
                              scenes=tool_scenes(args.tools) if args.tools else SCENES,
                              repeats=args.repeats, clutter=tuple(args.clutter),
                              look=args.look, scans=tuple(args.scans or ()))
    print(f"wrote {len(folders)} captures to {args.out}")
    return 0


def cmd_landmarks(args: argparse.Namespace) -> int:
    from gaafdex_core.landmarks import write_dataset_landmarks

    n, found = write_dataset_landmarks(Path(args.dataset), overwrite=args.overwrite)
    print(f"{found} of {n} exocentric images have a hand; landmarks written beside them")
    return 0


def cmd_objects(args: argparse.Namespace) -> int:
    from gaafdex_core.capture import import_capture
    from gaafdex_core.objects import ObjectParams, find_objects, render_objects

    cap = import_capture(Path(args.capture), frame=args.frame)
    scene = find_objects(cap, ObjectParams(method=args.method, support=args.support))
    if args.render:
        from gaafdex_core.io import write_image

        write_image(Path(args.render), render_objects(cap, scene))
    if args.json:
        print_json({"capture_id": cap.capture_id, **scene.to_json()})
        return 0
    plane = scene.plane
    print(f"{cap.capture_id}: " + ("no support plane" if plane is None else
          f"support plane n=({plane.normal[0]:+.3f}, {plane.normal[1]:+.3f}, "
          f"{plane.normal[2]:+.3f}), {plane.mask.mean():.0%} of the image") +
          f"; {len(scene.objects)} object candidates ({args.method})")
    for o in scene.objects:
        c, e = o.centre, o.extent
        print(f"  {o.id:2d} box {o.box} {o.pixel_area} px, centre ({c[0]:+.3f}, {c[1]:+.3f}, "
              f"{c[2]:+.3f}) m, extent {e[0]:.3f} × {e[1]:.3f} × {e[2]:.3f} m")
    if args.render:
        print(f"wrote {args.render}")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """The subcommands of this module."""
    cap = sub.add_parser("capture", help="import RGB-D captures and describe them")
    cap_sub = cap.add_subparsers(dest="capture_command", required=True)
    imp = cap_sub.add_parser("import", help="convert any supported source to a capture folder")
    imp.add_argument("src", help="capture folder, GraspNet/RealSense/TUM folder, .npz file, "
                     "or a bag (.bag, ROS 2 bag folder)")
    imp.add_argument("--out", required=True, help="the capture folder to write (for a bag: "
                     "the folder of the frames' capture folders)")
    imp.add_argument("--frame", type=int, default=0, help="frame of a multi-frame source")
    for k in ("fx", "fy", "cx", "cy"):
        imp.add_argument(f"--{k}", type=float, help=f"TUM only: override the default {k}")
    imp.add_argument("--tool", help="the tool shown (FAH name)")
    imp.add_argument("--tasks", nargs="*", help="the tasks that apply (FAH names)")
    for p in (imp,):
        p.add_argument("--every", type=positive_int, default=None,
                       help="bags: every N-th colour frame (default: every one)")
        p.add_argument("--at", type=float, nargs="+", metavar="SECONDS",
                       help="bags: the colour frames nearest these times from the bag's start")
        p.add_argument("--max-dt", type=float, default=0.02,
                       help="bags: the largest colour–depth stamp gap (s, default 0.02)")
        p.add_argument("--world-frame", help="bags: T_world_camera from /tf in this frame")
    imp.set_defaults(func=cmd_capture_import)
    info = cap_sub.add_parser("info", help="size, intrinsics, valid depth, depth range; for a "
                              "bag its topics and what an import would read")
    info.add_argument("src")
    info.add_argument("--frame", type=int, default=0)
    info.add_argument("--json", action="store_true")
    for p in (imp, info):
        p.add_argument("--color-topic", help="bags: the colour topic (when not one)")
        p.add_argument("--depth-topic", help="bags: the depth topic (when not one)")
        p.add_argument("--info-topic", help="bags: the colour CameraInfo topic")
    info.set_defaults(func=cmd_capture_info)

    obj = sub.add_parser("objects", help="the support plane and the object candidates of a "
                         "capture")
    obj.add_argument("capture", help="capture folder or any importable source")
    obj.add_argument("--frame", type=int, default=0, help="frame of a multi-frame source")
    obj.add_argument("--method", default="hybrid", choices=("hybrid", "dbscan", "components"),
                     help="hybrid (default: DBSCAN clusters split at depth edges and joined "
                     "again within one tool) | dbscan | components")
    obj.add_argument("--support", default="standing", choices=("standing", "largest"),
                     help="standing (default: the plane objects stand on, a desk rather than "
                     "the floor) | largest (the largest plane; nearest to up with a pose)")
    obj.add_argument("--render", metavar="OUT.png", help="draw the plane and the candidates")
    obj.add_argument("--json", action="store_true")
    obj.set_defaults(func=cmd_objects)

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
    ds.add_argument("--clutter", type=int, nargs=2, default=[0, 0], metavar=("LO", "HI"),
                    help="LO to HI other objects around (and touching) the tool in the "
                    "egocentric and test images (default 0 0: none, as before clutter)")
    ds.add_argument("--scans", nargs="*", metavar="TOOL.yaml",
                    help="scanned tools (a textured OBJ + a YAML of its functional regions, "
                    "docs/synth.md) rendered for their share of their tool's images")
    ds.add_argument("--look", default="plain", choices=("plain", "real"),
                    help="real: photographed surfaces, plastic/rubber/metal, several lights "
                    "with shadows, camera blur, noise and JPEG (default plain: as before)")
    ds.add_argument("--exo-max-hidden", type=float, metavar="SHARE",
                    help="ours: draw exocentric views until the hand covers at most this "
                    "share of the functional region (default: the views as before)")
    ds.add_argument("--quiet", action="store_true", help="no progress bar")
    ds.set_defaults(func=cmd_synth_dataset)
    ng = syn_sub.add_parser("negatives", help="crops of the object candidates that are not "
                            "tools, for `gaafdex train --negatives`")
    ng.add_argument("--out", required=True)
    ng.add_argument("--count", type=int, default=500, help="crops to write (default 500)")
    ng.add_argument("--seed", type=int, default=0)
    ng.add_argument("--clutter", type=int, nargs=2, default=[2, 6], metavar=("LO", "HI"),
                    help="other objects around the scene's tool (default 2 6)")
    ng.add_argument("--look", default="real", choices=("plain", "real"))
    ng.add_argument("--quiet", action="store_true", help="no progress bar")
    ng.set_defaults(func=cmd_synth_negatives)
    pv = syn_sub.add_parser("preview", help="a contact sheet of a synthetic dataset")
    pv.add_argument("dataset")
    pv.add_argument("--out", required=True, metavar="FILE.png|FILE.jpg")
    pv.set_defaults(func=cmd_synth_preview)
    sc = syn_sub.add_parser("scenes", help="write RGB-D scenes with GT heatmaps (default: "
                            "the sample scenes)")
    sc.add_argument("--out", required=True)
    sc.add_argument("--seed", type=int, default=0)
    sc.add_argument("--tools", nargs="*", metavar="TOOL", help="a scene of each of these tools "
                    "with all its tasks (default: the sample scenes' tools and tasks)")
    sc.add_argument("--repeats", type=positive_int, default=1,
                    help="renders of each scene (default 1)")
    sc.add_argument("--clutter", type=int, nargs=2, default=[0, 0], metavar=("LO", "HI"),
                    help="LO to HI other objects around the tool (default 0 0)")
    sc.add_argument("--look", default="plain", choices=("plain", "real"))
    sc.add_argument("--scans", nargs="*", metavar="TOOL.yaml", help="scanned tools, as for "
                    "`synth dataset`")
    sc.set_defaults(func=cmd_synth_scenes)

    lm = sub.add_parser("landmarks", help="MediaPipe hand landmarks beside every exocentric "
                        "image ([hands] extra)")
    lm.add_argument("dataset")
    lm.add_argument("--overwrite", action="store_true")
    lm.set_defaults(func=cmd_landmarks)
