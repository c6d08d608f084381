"""Benchmark: candidate recall of `gaafdex objects` — is the tool one of the candidates — on
synthetic cluttered RGB-D scenes and on the real adaptation scenes with depth, per setting.

``python benchmarks/objects.py [--repeats 2] [--seed 6161] [--clutter 2 6] [--look real]
[--scans benchmarks/scans/ycb_035_power_drill.yaml] [--settings …]`` renders every synthetic
task–tool pair ``--repeats`` times among ``--clutter`` other objects (``crops.scenes``'
renderer) and finds the candidates with each setting: the tool is found when a candidate's box
has IoU ≥ 0.5 with the box of its GT mask. Then the images of ``data/real/annotations.json``
that have depth (under ``$GAAFDEX_SHARED``, real_adapt: choosing on them is allowed; the
evaluation captures of ``reference/rgbd`` are not read here), each annotated tool × task a
case, found when a candidate's box has IoU ≥ 0.5 with the annotated box (as ``gaafdex
evaluate --real`` counts it). Per setting: recall, the mean number of candidates, the tool's
best mask IoU (synthetic) and the median seconds per capture; with ``--choose`` also what
follows from the candidates, as ``gaafdex predict CAPTURE --task T --tool NAME`` with no
object: how often the chosen candidate is the tool (box IoU ≥ 0.5; real: an annotated object
of that tool) and the contact lands on the task's region (synthetic: where the GT heat is at
least half its maximum; real: the annotated region, ``evaluate_real.proposal_outcome``, as
``gaafdex evaluate --real`` scores it), with the shipped demo checkpoint.
Prints a Markdown table.

Settings (``--settings``, :data:`SETTINGS`): the defaults (``hybrid``, the plane objects
stand on, objects from 3 × the plane's measured noise, every DBSCAN cluster cut at depth
edges and joined again within one tool), the largest plane as the support, the two other
changes of issue 33 each alone, the defaults before them, ``components`` and
``dbscan``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from crops import scenes  # benchmarks/crops.py: the synthetic scenes and their tool

from gaafdex_core.data.real import load_real_annotations
from gaafdex_core.evaluate_real import RECALL_IOU, image_capture, iou, proposal_outcome
from gaafdex_core.objects import ObjectParams, find_objects
from gaafdex_core.objects.scene import mask_box

#: the settings compared: the defaults, each change of issue 33 alone, and the others
SETTINGS = {
    "defaults": ObjectParams(),
    "largest plane (no standing objects)": ObjectParams(support="largest"),
    "before (no low objects, only wide clusters cut)": ObjectParams(object_sigmas=0.0,
                                                                     cut_every_cluster=False),
    "low objects only": ObjectParams(cut_every_cluster=False),
    "every cluster cut only": ObjectParams(object_sigmas=0.0),
    "components": ObjectParams(method="components"),
    "dbscan": ObjectParams(method="dbscan"),
    "low parts joined": ObjectParams(join_low_parts=True),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--seed", type=int, default=6161)
    ap.add_argument("--clutter", type=int, nargs=2, default=[2, 6])
    ap.add_argument("--look", default="real")
    ap.add_argument("--scans", nargs="*", default=["benchmarks/scans/ycb_035_power_drill.yaml"])
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    ap.add_argument("--annotations", default="data/real/annotations.json")
    ap.add_argument("--choose", action="store_true", help="also predict with the tool named")
    ap.add_argument("--checkpoint", default=None, help="--choose: default the demo's")
    args = ap.parse_args()
    predictor = None
    if args.choose:
        from gaafdex_core.predict import Predictor

        predictor = Predictor(args.checkpoint)
    shared = Path(os.environ.get("GAAFDEX_SHARED", "../shared"))
    settings = {s: SETTINGS[s] for s in args.settings}
    stats: dict[str, dict[str, list[float]]] = {
        s: {k: [] for k in ("syn_hit", "syn_iou", "syn_n", "real_hit", "real_n", "sec",
                            "syn_chosen", "syn_contact", "real_chosen", "real_contact")}
        for s in settings}
    n_syn = 0
    for sc in scenes(args.repeats, args.seed, clutter=tuple(args.clutter), look=args.look,
                     scans=tuple(args.scans)):
        n_syn += 1
        gt_mask = sc.tool_mask
        gt_box = mask_box(gt_mask)
        for name, params in settings.items():
            t0 = time.perf_counter()
            found = find_objects(sc.capture, params)
            stats[name]["sec"].append(time.perf_counter() - t0)
            best = max((iou(o.box, gt_box) for o in found.objects), default=0.0)
            best_mask = max((float((o.mask & gt_mask).sum() / (o.mask | gt_mask).sum())
                             for o in found.objects), default=0.0)
            stats[name]["syn_hit"].append(float(best >= RECALL_IOU))
            stats[name]["syn_iou"].append(best_mask)
            stats[name]["syn_n"].append(len(found.objects))
            if predictor is not None and found.objects:
                prop = predictor.predict(sc.capture, sc.task, objects=found, tool=sc.tool)[0]
                u, v = prop.grasp.contact_pixel
                box = (prop.object or {}).get("box") or (0, 0, 0, 0)
                stats[name]["syn_chosen"].append(float(iou(box, gt_box) >= RECALL_IOU))
                stats[name]["syn_contact"].append(float(sc.off_region[v, u] == 0))
    images = [im for im in load_real_annotations(args.annotations, shared)
              if im.depth is not None]
    for im in images:
        capture = image_capture(im, shared)
        for name, params in settings.items():
            t0 = time.perf_counter()
            found = find_objects(capture, params)
            stats[name]["sec"].append(time.perf_counter() - t0)
            stats[name]["real_n"].append(len(found.objects))
            for obj in im.objects:
                best = max((iou(o.box, obj.box) for o in found.objects), default=0.0)
                stats[name]["real_hit"] += [float(best >= RECALL_IOU)] * len(obj.regions)
                if predictor is None or not found.objects:
                    continue
                for task in obj.regions:
                    prop = predictor.predict(capture, task, objects=found, tool=obj.tool)[0]
                    ok, hit = proposal_outcome(im, obj.tool, task, prop)
                    stats[name]["real_chosen"].append(float(ok))
                    stats[name]["real_contact"].append(float(hit))
    n_real = len(stats[next(iter(settings))]["real_hit"])
    print(f"{n_syn} synthetic scenes (clutter {args.clutter[0]}–{args.clutter[1]}, look "
          f"{args.look}, seed {args.seed}); {len(images)} real_adapt images with depth, "
          f"{n_real} cases\n")
    choose = ("synthetic: tool chosen | … contact on region | real: tool chosen | … contact "
              "on region | ") if predictor is not None else ""
    print("| setting | synthetic recall | tool's mask IoU (mean) | candidates (synthetic) | "
          f"real recall | candidates (real) | {choose}s / capture (median) |")
    print("| --- " * (7 + 4 * (predictor is not None)) + "|")

    def rate(values: list[float]) -> str:
        return f"{100 * np.mean(values):.0f} % ({int(sum(values))}/{len(values)})"

    for name, s in stats.items():
        cells = [f"{100 * np.mean(s['syn_hit']):.1f} %", f"{np.mean(s['syn_iou']):.3f}",
                 f"{np.mean(s['syn_n']):.1f}", rate(s["real_hit"]), f"{np.mean(s['real_n']):.1f}"]
        if predictor is not None:
            cells += [rate(s[k]) for k in ("syn_chosen", "syn_contact", "real_chosen",
                                           "real_contact")]
        print(f"| {name} | " + " | ".join(cells) + f" | {np.median(s['sec']):.2f} |")


if __name__ == "__main__":
    main()
