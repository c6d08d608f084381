"""Benchmark: grasp proposals on the real captures, against annotations made by looking.

``python benchmarks/real.py [--shared ../shared] [--checkpoint CK] [--part-memory FILE]
[--sheet OUT.jpg]`` runs
every case of ``benchmarks/real_annotations.json`` (a capture, a task, the tool, the region
where the functional finger should go) with the checkpoint (default: the demo one) in
three modes:

- ``whole image``: the model on the whole image, as before objects existed;
- ``auto object``: ``gaafdex objects``' candidates, each scored for the task, the best chosen;
- ``tool named``: the same candidates with the case's tool named and no object, as
  ``gaafdex predict --tool T`` (P(tool) × the task score, docs/real.md);
- ``chosen object``: the candidate an operator would pick (the one whose box overlaps the
  annotated object's box most) with the case's tool, as ``--object ID --tool T``.

With ``--objects`` it first measures the three object-candidate methods of
:mod:`gaafdex_core.objects` on every real capture: how many candidates, the best box IoU with
each annotated object, and the time.

It prints one row per case and mode (the object worked on and its box IoU with the annotated
object, the contact pixel, hit or miss, the gesture), the hit rates per mode, the cases whose
object instance was seen in training apart from the unseen ones (``--seen``; the demo
checkpoint's fine-tuning set has the scanned YCB drill), and draws a contact sheet. The real
captures are evaluation data only: nothing is trained or tuned on them.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from gaafdex_core.capture import import_capture
from gaafdex_core.evaluate_real import iou
from gaafdex_core.io import write_image
from gaafdex_core.objects import METHODS, ObjectParams, Target, find_objects
from gaafdex_core.predict import Predictor
from gaafdex_core.render import blend_heat

ANNOTATIONS = Path(__file__).with_name("real_annotations.json")
MODES = ("whole image", "auto object", "tool named", "chosen object")
#: the annotated objects whose instance the demo checkpoint was trained on (``--seen``: those
#: of another checkpoint)
DEMO_SEEN: tuple[str, ...] = ("drill",)  # the YCB drill scan, in its fine-tuning set


def inside(pixel: tuple[int, int], boxes: list[list[int]]) -> bool:
    """Whether a pixel lies in any of the boxes."""
    u, v = pixel
    return any(b[0] <= u < b[2] and b[1] <= v < b[3] for b in boxes)


def tile(capture: Any, heat: np.ndarray, pixel: tuple[int, int], case: dict, obj_box: list[int],
         worked: list[int] | None, label: str, size: int = 300) -> np.ndarray:
    """One contact-sheet tile: the heat over the image around the annotated object, the
    annotated regions (green), the box worked on (white) and the contact (magenta)."""
    img = blend_heat(capture.color, heat, "heat_over_rgb", 0.5).copy()
    for b in case["region"]:
        cv2.rectangle(img, (b[0], b[1]), (b[2] - 1, b[3] - 1), (0, 255, 0), 2)
    if worked is not None:
        cv2.rectangle(img, (worked[0], worked[1]), (worked[2] - 1, worked[3] - 1),
                      (255, 255, 255), 2)
    cv2.circle(img, pixel, 9, (255, 255, 255), 3)
    cv2.circle(img, pixel, 5, (255, 0, 255), -1)
    u0, v0, u1, v1 = obj_box
    side = int(max(u1 - u0, v1 - v0) * 1.6)
    cu, cv = (u0 + u1) // 2, (v0 + v1) // 2
    a, b = max(0, cu - side // 2), max(0, cv - side // 2)
    crop = img[b:b + side, a:a + side]
    crop = cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA)
    cv2.rectangle(crop, (0, 0), (size - 1, 22), (0, 0, 0), -1)
    cv2.putText(crop, label, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                cv2.LINE_AA)
    return crop


def run(shared: Path, checkpoint: str | None, sheet: Path | None, seen: set[str],
        part_memory: str | None = None) -> list[dict]:
    """Every case in every mode; returns the rows (and writes the sheet)."""
    notes = json.loads(ANNOTATIONS.read_text())
    predictor = Predictor(checkpoint, part_memory=part_memory)
    rows, tiles = [], []
    for name, cap_notes in notes["captures"].items():
        capture = import_capture(shared / "reference" / "rgbd" / cap_notes["source"])
        scene = find_objects(capture)
        for case in cap_notes["cases"]:
            obj_box = cap_notes["objects"][case["object"]]
            best = max(scene.objects, key=lambda o: iou(o.box, obj_box), default=None)
            row_tiles = []
            for mode in MODES:
                if mode == "whole image":
                    prop, m = predictor.predict(capture, case["task"], target=Target())
                elif mode == "auto object":
                    prop, m = predictor.predict(capture, case["task"], objects=scene)
                elif mode == "tool named":
                    prop, m = predictor.predict(capture, case["task"], objects=scene,
                                                tool=case["tool"])
                else:
                    target = Target() if best is None else Target.of(best)
                    prop, m = predictor.predict(capture, case["task"], target=target,
                                                tool=case["tool"])
                worked = prop.object["box"] if prop.object else None
                pixel = tuple(int(x) for x in prop.grasp.contact_pixel)
                hit = inside(pixel, case["region"])
                rows.append({
                    "capture": name, "task": case["task"], "tool": case["tool"], "mode": mode,
                    "object": None if prop.object is None else prop.object["id"],
                    "object_iou": 0.0 if worked is None else iou(worked, obj_box),
                    "contact": list(pixel), "hit": hit, "gesture": prop.grasp.gesture_id,
                    "gesture_name": prop.gesture_name,
                    "seen": case["object"] in seen})
                label = f"{name} {case['task']} · {mode}: {'HIT' if hit else 'miss'}"
                row_tiles.append(tile(capture, m["fine"], pixel, case, obj_box, worked, label))
            tiles.append(np.hstack(row_tiles))
    if sheet is not None and tiles:
        write_image(sheet, np.vstack(tiles), quality=85)
    return rows


def objects_table(shared: Path) -> None:
    """The object-candidate methods on every real capture (see the module docstring)."""
    import time

    notes = json.loads(ANNOTATIONS.read_text())
    print("| capture | object | " + " | ".join(f"{m}: candidates, best IoU, s" for m in METHODS)
          + " |")
    print("| --- | --- | " + " | ".join("---" for _ in METHODS) + " |")
    for name, cap_notes in notes["captures"].items():
        capture = import_capture(shared / "reference" / "rgbd" / cap_notes["source"])
        cells: dict[str, list[str]] = {k: [] for k in cap_notes["objects"]}
        for method in METHODS:
            t = time.perf_counter()
            scene = find_objects(capture, ObjectParams(method=method))
            dt = time.perf_counter() - t
            for obj_name, box in cap_notes["objects"].items():
                best = max((iou(o.box, box) for o in scene.objects), default=0.0)
                cells[obj_name].append(f"{len(scene.objects)}, {best:.2f}, {dt:.1f}")
        for obj_name, row in cells.items():
            print(f"| {name} | {obj_name} | " + " | ".join(row) + " |")
    print()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--shared", default=os.environ.get("GAAFDEX_SHARED", "../shared"))
    p.add_argument("--checkpoint")
    p.add_argument("--part-memory", help="with this part memory (gaafdex real memory)")
    p.add_argument("--sheet", default="docs/real_captures.jpg")
    p.add_argument("--json", help="also write the rows here")
    p.add_argument("--objects", action="store_true", help="also measure the object methods")
    p.add_argument("--seen", nargs="*", metavar="OBJECT",
                   help="the annotated objects whose instance the checkpoint was trained on "
                   f"(default: the demo checkpoint's, {list(DEMO_SEEN)}; none for another)")
    args = p.parse_args()
    if args.seen is None:  # the demo's, unless another checkpoint is named
        args.seen = [] if args.checkpoint else list(DEMO_SEEN)
    if args.objects:
        objects_table(Path(args.shared))
    rows = run(Path(args.shared), args.checkpoint, Path(args.sheet) if args.sheet else None,
               set(args.seen), args.part_memory)
    print("| capture | task | mode | object (IoU) | contact | hit | gesture |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        obj = "whole image" if r["object"] is None and r["object_iou"] == 0 else (
            f"{r['object']} ({r['object_iou']:.2f})")
        print(f"| {r['capture']} | {r['task']} {r['tool']} | {r['mode']} | {obj} | "
              f"{tuple(r['contact'])} | {'hit' if r['hit'] else 'miss'} | "
              f"{r['gesture']} {r['gesture_name']} |")
    print()
    print("| mode | hits (all) | seen instances | unseen instances |")
    print("| --- | --- | --- | --- |")
    for mode in MODES:
        mine = [r for r in rows if r["mode"] == mode]
        seen = [r for r in mine if r["seen"]]
        unseen = [r for r in mine if not r["seen"]]

        def rate(rs: list[dict]) -> str:
            return f"{sum(r['hit'] for r in rs)}/{len(rs)}" if rs else "—"

        print(f"| {mode} | {rate(mine)} | {rate(seen)} | {rate(unseen)} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    if args.sheet:
        print(f"\nwrote {args.sheet}")


if __name__ == "__main__":
    main()
