"""Evaluation on an FAH-layout test split: KLD/SIM/NSS of the fine and coarse maps, two
baselines (a centred Gaussian prior and the coarse-only, LOCATE-style branch), gesture
accuracy per task × tool, median inference latency, and a grid of overlays."""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from gaafdex_core.data.corrections import DEFAULT_HOLDOUT_EVERY, CorrectionSet
from gaafdex_core.data.fah import FAHDataset, read_gt
from gaafdex_core.errors import InputError
from gaafdex_core.io import read_color, write_image
from gaafdex_core.metrics import centred_gaussian, score_maps
from gaafdex_core.model.features import cached_features
from gaafdex_core.model.inference import heads_maps, upsample
from gaafdex_core.predict import Predictor
from gaafdex_core.render import blend_heat
from gaafdex_core.taxonomy import TASKS


def _overlay(rgb: np.ndarray, heat: np.ndarray) -> np.ndarray:
    return blend_heat(rgb, np.clip(heat, 0, 1), "heat_over_rgb", 0.6)


def evaluate(data: str | Path, checkpoint: str | Path | None = None, *, device: str = "cpu",
             grid_png: str | Path | None = None, latency_runs: int = 10,
             progress: bool = False) -> dict[str, Any]:
    """Score a checkpoint (default: the demo one) on ``data``'s test split."""
    ds = FAHDataset.load(data, need_train=False)
    predictor = Predictor(checkpoint, device=device)
    feats = cached_features(predictor.backbone, predictor.backbone_id,
                            [im.path for im in ds.test], size=predictor.image_size, views=1,
                            cache_root=predictor.feature_cache, device=device,
                            progress=progress, desc="test features")
    task = torch.tensor([TASKS.index(im.task) for im in ds.test])
    fine, coarse, gesture = heads_maps(predictor.heads, feats.keys[:, 0], task, device)
    gts = [read_gt(im) for im in ds.test]
    prior = [centred_gaussian(g.shape) for g in gts]
    result: dict[str, Any] = {
        "checkpoint": predictor.checkpoint.name,
        "images": len(ds.test),
        "fine": score_maps(list(fine), gts),
        "coarse_only_baseline": score_maps(list(coarse), gts),
        "centred_prior_baseline": score_maps(prior, gts),
    }
    pred_g = gesture.argmax(1)
    per_pair: dict[str, dict[str, float]] = {}
    for im, p in zip(ds.test, pred_g, strict=True):
        counts = per_pair.setdefault(f"{im.task}/{im.tool}", {"n": 0, "correct": 0})
        counts["n"] += 1
        counts["correct"] += int(p == im.gesture)
    for counts in per_pair.values():
        counts["accuracy"] = counts["correct"] / counts["n"]
    result["gesture_accuracy"] = {
        "overall": float(np.mean([p == im.gesture for im, p in zip(ds.test, pred_g,
                                                                  strict=True)])),
        "per_pair": dict(sorted(per_pair.items())),
    }
    # latency: one capture-sized image, backbone + heads, batch 1
    img = read_color(ds.test[0].path)
    times = []
    for _ in range(latency_runs + 1):
        t0 = time.perf_counter()
        predictor.maps(img, ds.test[0].task)
        times.append(time.perf_counter() - t0)
    result["latency_ms_median"] = 1000 * statistics.median(times[1:])
    result["device"] = device
    if grid_png is not None:
        rows: list[np.ndarray] = []
        seen: set[tuple[str, str]] = set()
        for i, im in enumerate(ds.test):
            key = (im.task, im.tool)
            if key in seen:
                continue
            seen.add(key)
            rgb = cv2.resize(read_color(im.path), (320, 240))
            g = cv2.resize(gts[i], (320, 240))
            tiles = [rgb, _overlay(rgb, g), _overlay(rgb, upsample(fine[i], (240, 320))),
                     _overlay(rgb, upsample(coarse[i], (240, 320)))]
            row = np.concatenate(tiles, axis=1)
            cv2.putText(row, f"{im.task} {im.tool}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                        (255, 255, 255), 2, cv2.LINE_AA)
            cv2.putText(row, f"{im.task} {im.tool}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                        (20, 20, 20), 1, cv2.LINE_AA)
            rows.append(row)
        header = np.full((24, rows[0].shape[1], 3), 255, np.uint8)
        for j, name in enumerate(("image", "GT", "fine (GAAF-Dex)", "coarse (LOCATE-style)")):
            cv2.putText(header, name, (6 + 320 * j, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                        (20, 20, 20), 1, cv2.LINE_AA)
        write_image(Path(grid_png), np.concatenate([header, *rows], axis=0))
    return result


def format_table(result: dict[str, Any]) -> str:
    """The evaluation as a Markdown table, in the published table's form."""
    lines = [f"Checkpoint: {result['checkpoint']} — {result['images']} test images, "
             f"median latency {result['latency_ms_median']:.1f} ms ({result['device']})", "",
             "| map | KLD ↓ | SIM ↑ | NSS ↑ |", "| --- | --- | --- | --- |"]
    for key, name in (("fine", "GAAF-Dex fine map"),
                      ("coarse_only_baseline", "coarse only (LOCATE-style)"),
                      ("centred_prior_baseline", "centred Gaussian prior")):
        s = result[key]
        lines.append(f"| {name} | {s['KLD']:.3f} | {s['SIM']:.3f} | {s['NSS']:.3f} |")
    ga = result["gesture_accuracy"]
    lines += ["", f"Gesture accuracy: {100 * ga['overall']:.1f} % overall", "",
              "| task / tool | images | gesture accuracy |", "| --- | --- | --- |"]
    for pair, row in ga["per_pair"].items():
        lines.append(f"| {pair} | {row['n']} | {100 * row['accuracy']:.1f} % |")
    return "\n".join(lines)


def evaluate_corrections(review_dir: str | Path, checkpoint: str | Path | None = None, *,
                         device: str = "cpu", holdout_every: int = DEFAULT_HOLDOUT_EVERY,
                         part: str = "held-out", predictor: Predictor | None = None,
                         quiet: bool = False) -> dict[str, Any]:
    """Score a checkpoint on operators' corrections: the fine map against each record's
    heatmap (KLD/SIM/NSS) and the gesture against the record's gesture, on the export's
    held-out part (``part`` "held-out"), its training part ("train") or all of it."""
    full = CorrectionSet.load(review_dir, quiet=quiet)
    train_part, held = full.split(holdout_every)
    chosen = {"held-out": held, "train": train_part, "all": full}.get(part)
    if chosen is None:
        raise InputError(None, "--part", "held-out, train or all", part)
    if not len(chosen):
        raise InputError(full.root, part, "some accepted or corrected records", "none")
    predictor = predictor or Predictor(checkpoint, device=device)
    preds, gts, right = [], [], []
    for i, s in enumerate(chosen.samples):
        m = predictor.maps(chosen.image(i), s.task)
        preds.append(m["fine"])
        gts.append(chosen.heatmap(i))
        right.append(int(np.argmax(m["gesture_scores"])) == s.gesture_id)
    return {"checkpoint": predictor.checkpoint.name, "part": part, "records": len(chosen),
            "fine": score_maps(preds, gts), "gesture_accuracy": float(np.mean(right))}


def format_corrections(result: dict[str, Any]) -> str:
    """A one-table summary of :func:`evaluate_corrections`."""
    f = result["fine"]
    return "\n".join([
        f"Checkpoint: {result['checkpoint']} — {result['records']} corrected records "
        f"({result['part']})", "",
        "| KLD ↓ | SIM ↑ | NSS ↑ | gesture accuracy |", "| --- | --- | --- | --- |",
        f"| {f['KLD']:.3f} | {f['SIM']:.3f} | {f['NSS']:.3f} | "
        f"{100 * result['gesture_accuracy']:.1f} % |"])
