"""Benchmark: do the frozen backbone's features tell a drill's trigger from its grip? Measured
on synthetic cluttered scenes of the drill (the procedural one and a scanned one), with no
model heads: how far apart the two parts' tokens are, and how often a token is nearer its
own part's mean than the other's (leave one scene out).

``python benchmarks/part_features.py [--repeats 60] [--seed 9494] [--image-size 224]
[--key-blocks 12 …] [--scans YAML…]`` renders the drill ``--repeats`` times among 2–6
clutter objects with the real look (a scan for its YAML's share), crops the tool's candidate
as prediction does, runs the backbone at ``--image-size`` (the keys of each of
``--key-blocks``: 12, the last, is the paper's; a middle one is ``gaafdex train
--key-block``) and labels each token by the press and hold GT heatmaps area-pooled to the
token grid, each over its maximum (a part's token: at least half of it, and more than the
other part's). Keys are centred on the crop's mean token and L2-normalised. Per kind of
drill and key block it prints the scenes, the part tokens, the cosine similarity of the two
parts' mean keys, and the nearest-mean accuracy of part tokens against the other scenes'
means, balanced over the two parts (50 %: the features do not tell them apart).
Synthetic data only: the real captures are not used.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from gaafdex_core.data.synth.render_samples import render_scene_sample
from gaafdex_core.model.config import DEPTH, is_key_block
from gaafdex_core.model.inference import images_keys
from gaafdex_core.objects import Target, crop_image, crop_map, find_objects
from gaafdex_core.predict import Predictor

PARTS = ("press", "hold")


def part_tokens(pred: Predictor, repeats: int, seed: int, scans: tuple[str, ...],
                blocks: tuple[int, ...] = (DEPTH,)
                ) -> dict[tuple[str, int], list[tuple[np.ndarray, np.ndarray]]]:
    """Per kind of drill ("procedural", "scan") and key block: each scene's (trigger tokens,
    grip tokens), backbone keys (T×C) centred on the crop's mean token and L2-normalised."""
    out: dict[tuple[str, int], list[tuple[np.ndarray, np.ndarray]]] = {
        (kind, b): [] for kind in ("procedural", "scan") for b in blocks}
    for k in range(repeats):
        rng = np.random.default_rng([seed, k])
        capture, ego = render_scene_sample("drill", PARTS, rng, f"drill_{k}", clutter=(2, 6),
                                           look="real", scans=scans)
        tool = find_objects(capture).holding_most(sum(ego.heatmaps[p] for p in PARTS))
        if tool is None:
            continue
        crop = pred.crop(Target.of(tool))
        image = crop_image(capture.color, crop)
        h = w = pred.image_size // pred.backbone.patch_size
        pooled = {}
        for p in PARTS:
            m = cv2.resize(crop_map(ego.heatmaps[p], crop), (w, h),
                           interpolation=cv2.INTER_AREA).ravel()
            pooled[p] = m / m.max() if m.max() > 0 else m
        a, b = pooled["press"], pooled["hold"]
        trigger, grip = (a >= 0.5) & (a > b), (b >= 0.5) & (b > a)
        if not (trigger.any() and grip.any()):
            continue
        kind = "scan" if ego.tool.meta.get("scanned") else "procedural"
        for block in blocks:
            pred.backbone.key_block = block
            keys = images_keys(pred.backbone, [image], image_size=pred.image_size,
                               autocast=False)[0].numpy()
            tokens = keys.reshape(keys.shape[0], -1).T
            tokens = tokens - tokens.mean(0)  # the crop's common component out
            tokens /= np.linalg.norm(tokens, axis=1, keepdims=True) + 1e-8
            out[kind, block].append((tokens[trigger], tokens[grip]))
    return out


def separability(scenes: list[tuple[np.ndarray, np.ndarray]]) -> tuple[int, int, float, float]:
    """Part tokens (trigger, grip), the cosine similarity of the two parts' means over all
    scenes, and the leave-one-scene-out nearest-mean accuracy of the part tokens (the mean of
    the two parts' accuracies, so that the larger grip does not outweigh the trigger)."""
    trig = np.concatenate([s[0] for s in scenes])
    grip = np.concatenate([s[1] for s in scenes])
    mt, mg = trig.mean(0), grip.mean(0)
    cos = float(mt @ mg / (np.linalg.norm(mt) * np.linalg.norm(mg)))
    right = np.zeros(2)
    count = np.zeros(2)
    for i, (t, g) in enumerate(scenes):
        rest = [s for j, s in enumerate(scenes) if j != i]
        if not rest:
            continue
        rt = np.concatenate([s[0] for s in rest]).mean(0)
        rg = np.concatenate([s[1] for s in rest]).mean(0)
        right += [((t @ rt) > (t @ rg)).sum(), ((g @ rg) > (g @ rt)).sum()]
        count += [len(t), len(g)]
    return len(trig), len(grip), cos, float(np.mean(right / np.maximum(count, 1)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=60)
    ap.add_argument("--seed", type=int, default=9494)
    ap.add_argument("--image-size", type=int, default=224)
    ap.add_argument("--key-blocks", type=int, nargs="+", default=[DEPTH],
                    help=f"backbone blocks (1 … {DEPTH}) whose keys are measured, a row each")
    ap.add_argument("--scans", nargs="+", default=["benchmarks/scans/ycb_035_power_drill.yaml"])
    args = ap.parse_args()
    if not all(is_key_block(b) for b in args.key_blocks):
        ap.error(f"--key-blocks: blocks 1 … {DEPTH}, got {args.key_blocks}")
    pred = Predictor()
    pred.image_size = args.image_size
    found = part_tokens(pred, args.repeats, args.seed, tuple(args.scans),
                        tuple(args.key_blocks))
    print(f"drill scenes: {args.repeats} (seed {args.seed}), backbone at {args.image_size} px, "
          "tool's crop as prediction takes it\n")
    print("| drill | key block | scenes | trigger tokens | grip tokens | cosine of the part "
          "means | nearest-mean accuracy (leave one scene out) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for (kind, block), scenes in found.items():
        if not scenes:
            print(f"| {kind} | {block} | 0 | — | — | — | — |")
            continue
        nt, ng, cos, acc = separability(scenes)
        print(f"| {kind} | {block} | {len(scenes)} | {nt} | {ng} | {cos:.3f} | {acc:.0%} |")


if __name__ == "__main__":
    main()
