"""Benchmark: the margin and aspect of the crop the model sees of an object, measured on
synthetic RGB-D scenes (each tool of the generator among 1–3 distractors, its GT heatmap
known).

``python benchmarks/crops.py [--repeats 4] [--seed 4242] [--checkpoint CK] [--margins …]
[--aspects …]`` renders every
synthetic task–tool pair ``--repeats`` times as a scene (:func:`render_scene_sample`, the
sample scenes' renderer), finds the object candidates, takes the one holding most of the GT heat
(the tool, as an operator would choose it) and predicts on its crop at each margin of
``--margins`` (of the box's larger side, on each side) and aspect of ``--aspects`` (width :
height; 1.0 square, 1.333 the training images' 640 × 480), and on the whole image. Per crop:
the fine map's KLD / SIM / NSS against the GT (``--protocol gt-size``), how often the contact
pixel (the map's peak) lies where the GT heat is at least half its maximum, the gesture
accuracy, and the median distance (pixels) of the contact from that region (0 on it: a
region smaller than a token shows its near misses here). Prints a Markdown table, and the
first crop's row per pair (a scanned tool's scenes apart). ``--clutter MIN MAX``, ``--look
real``, ``--scans YAML…`` and ``--pairs TASK:TOOL…`` render cluttered, real-look scenes,
scanned tools (their share of the samples is the YAML's ``fraction``) and only some pairs.
Synthetic data only: the real captures are not used.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator, Sequence
from typing import NamedTuple

import cv2
import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.data.synth.dataset import SYNTH_PAIRS
from gaafdex_core.data.synth.render_samples import render_scene_sample
from gaafdex_core.metrics import kld, nss, sim
from gaafdex_core.objects import Target, find_objects
from gaafdex_core.predict import Predictor
from gaafdex_core.taxonomy import gesture_for


class Scene(NamedTuple):
    """One benchmark scene: the task, the tool, the capture, the task's GT heatmap, the
    object candidates, the index of the one holding most of the GT heat (the tool; None when
    no candidate holds any) and whether the tool is a scan; ``off_region``: each pixel's
    distance from the GT region (where the GT is at least half its maximum; 0 on it);
    ``tool_mask``: the tool's pixels."""

    task: str
    tool: str
    capture: RGBDCapture
    gt: np.ndarray
    off_region: np.ndarray
    targets: list[Target]
    best: int | None
    scanned: bool
    tool_mask: np.ndarray


def scenes(repeats: int, seed: int, *, clutter: tuple[int, int] = (0, 0), look: str = "plain",
           scans: tuple[str, ...] = (), pairs: Sequence[tuple[str, str]] = SYNTH_PAIRS
           ) -> Iterator[Scene]:
    """Every task–tool pair of ``pairs`` rendered ``repeats`` times as a scene
    (``clutter``, ``look`` and ``scans`` as in :func:`render_scene`)."""
    for i, (task, tool) in enumerate(SYNTH_PAIRS):
        if (task, tool) not in pairs:
            continue
        for k in range(repeats):
            rng = np.random.default_rng([seed, i, k])
            capture, ego = render_scene_sample(tool, (task,), rng, f"{tool}_{task}_{k}",
                                               clutter=clutter, look=look, scans=scans)
            gt = ego.heatmaps[task]
            found = find_objects(capture)
            held = found.holding_most(gt)  # ids are the candidates' positions
            outside = (gt < 0.5 * gt.max()).astype(np.uint8)
            off_region = cv2.distanceTransform(outside, cv2.DIST_L2, 5)
            yield Scene(task, tool, capture, gt, off_region,
                        [Target.of(o) for o in found.objects],
                        None if held is None else held.id,
                        bool(ego.tool.meta.get("scanned")), ego.tool_mask)


Row = tuple[float, float, float, bool, bool, float]


def score(m: dict, sc: Scene) -> Row:
    """A prediction's fine-map KLD / SIM / NSS against the scene's GT, whether its peak is
    where the GT is at least half its maximum, whether its gesture is the pair's, and how far
    (pixels) its peak lies from that GT region (0 on it)."""
    v, u = np.unravel_index(int(np.argmax(m["fine"])), m["fine"].shape)
    off = float(sc.off_region[v, u])
    return (kld(m["fine"], sc.gt), sim(m["fine"], sc.gt), nss(m["fine"], sc.gt), off == 0,
            int(np.argmax(m["gesture_scores"])) == gesture_for(sc.task, sc.tool), off)


def print_table(rows: dict[str, list[Row]], first: str) -> None:
    """The Markdown table of :func:`score`'s means per variant (``first``: its column head;
    the peak's distance from the GT region as a median)."""
    print(f"| {first} | KLD ↓ | SIM ↑ | NSS ↑ | contact on the GT region | gesture | "
          "contact to the GT region (median px) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, r in rows.items():
        x = np.array(r, dtype=float)
        print(f"| {name} | {x[:, 0].mean():.3f} | {x[:, 1].mean():.3f} | {x[:, 2].mean():.3f} "
              f"| {x[:, 3].mean():.0%} | {x[:, 4].mean():.0%} | {np.median(x[:, 5]):.1f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--seed", type=int, default=4242)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--margins", type=float, nargs="+", default=[0.15, 0.5])
    ap.add_argument("--aspects", type=float, nargs="+", default=[1.0, 4 / 3])
    ap.add_argument("--clutter", type=int, nargs=2, default=[0, 0])
    ap.add_argument("--look", default="plain")
    ap.add_argument("--scans", nargs="+", default=[], help="scanned tools' YAML files")
    ap.add_argument("--pairs", nargs="+", default=None, metavar="TASK:TOOL",
                    help="only these task-tool pairs (default: all)")
    args = ap.parse_args()
    pairs = SYNTH_PAIRS if args.pairs is None else [tuple(p.split(":", 1)) for p in args.pairs]
    unknown = [":".join(p) for p in pairs if p not in SYNTH_PAIRS]
    if unknown:
        ap.error(f"--pairs: not a synthetic task:tool pair: {', '.join(unknown)} (one of "
                 f"{', '.join(f'{t}:{o}' for t, o in SYNTH_PAIRS)})")
    pred = Predictor(args.checkpoint)  # one backbone; each variant sets the crop it uses
    variants: list[tuple[str, tuple[float, float] | None]] = [("whole image", None)]
    variants += [(f"margin {m:.2f}, aspect {a:.3f}", (m, a)) for m in args.margins
                 for a in args.aspects]
    rows: dict[str, list[Row]] = {v[0]: [] for v in variants}
    by_pair: dict[str, list[Row]] = {}
    skipped = 0
    for sc in scenes(args.repeats, args.seed, clutter=(args.clutter[0], args.clutter[1]),
                     look=args.look, scans=tuple(args.scans), pairs=pairs):
        if sc.best is None:
            skipped += 1
            continue
        for name, crop in variants:
            if crop is not None:
                pred.crop_margin, pred.crop_aspect = crop
            target = Target() if crop is None else sc.targets[sc.best]
            row = score(pred.target_maps(sc.capture, sc.task, [target])[0], sc)
            rows[name].append(row)
            if name == variants[1][0]:  # the first crop, per pair (and scan or not)
                key = f"{sc.task} {sc.tool}" + (" (scan)" if sc.scanned else "")
                by_pair.setdefault(key, []).append(row)
    n = len(rows["whole image"])
    print(f"{n} synthetic scenes ({len(pairs)} pairs × {args.repeats}, seed {args.seed}, "
          f"clutter {args.clutter[0]}–{args.clutter[1]}, look {args.look}; {skipped} without "
          f"a candidate on the tool)\n")
    print_table(rows, "what the model sees")
    print(f"\nper pair, on the {variants[1][0]} crop:\n")
    print_table({f"{k} ({len(v)} scenes)": v for k, v in sorted(by_pair.items())},
                "task, tool")


if __name__ == "__main__":
    main()
