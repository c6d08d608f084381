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
from gaafdex_core.metrics import Protocol, centred_gaussian, score_maps
from gaafdex_core.model.features import cached_features
from gaafdex_core.model.inference import heads_maps, upsample
from gaafdex_core.predict import Predictor
from gaafdex_core.render import blend_heat
from gaafdex_core.taxonomy import TASKS


def _overlay(rgb: np.ndarray, heat: np.ndarray) -> np.ndarray:
    return blend_heat(rgb, np.clip(heat, 0, 1), "heat_over_rgb", 0.6)


def gesture_table(pairs: list[tuple[str, str]], right: list[bool]) -> dict[str, Any]:
    """The paper's gesture table: accuracy per task × tool cell, AA (the mean of the cells'
    accuracies) per task, per tool and overall, and the plain accuracy over images."""
    cells: dict[str, dict[str, list[int]]] = {}
    for (task, tool), ok in zip(pairs, right, strict=True):
        cell = cells.setdefault(task, {}).setdefault(tool, [0, 0])
        cell[0] += int(ok)
        cell[1] += 1
    acc = {t: {o: c / n for o, (c, n) in row.items()} for t, row in cells.items()}
    tools = sorted({o for row in acc.values() for o in row})
    return {
        "cells": {t: {o: {"correct": c, "n": n, "accuracy": c / n}
                      for o, (c, n) in sorted(row.items())} for t, row in sorted(cells.items())},
        "aa_per_task": {t: float(np.mean(list(row.values()))) for t, row in sorted(acc.items())},
        "aa_per_tool": {o: float(np.mean([row[o] for row in acc.values() if o in row]))
                        for o in tools},
        "aa": float(np.mean([a for row in acc.values() for a in row.values()])),
        "overall": float(np.mean(right)),
    }


def format_gesture_table(table: dict[str, Any]) -> list[str]:
    """:func:`gesture_table` as Markdown: tasks down, tools across, AA last (— no images)."""
    tools = list(table["aa_per_tool"])
    lines = ["| task \\ tool | " + " | ".join(tools) + " | AA |",
             "| --- |" + " --- |" * (len(tools) + 1)]
    for task, row in table["cells"].items():
        cells = [f"{100 * row[o]['accuracy']:.0f}" if o in row else "—" for o in tools]
        lines.append(f"| {task} | " + " | ".join(cells)
                     + f" | {100 * table['aa_per_task'][task]:.1f} |")
    lines.append("| AA | " + " | ".join(f"{100 * table['aa_per_tool'][o]:.1f}" for o in tools)
                 + f" | **{100 * table['aa']:.1f}** |")
    return lines


def evaluate(data: str | Path, checkpoint: str | Path | None = None, *, device: str = "cpu",
             grid_png: str | Path | None = None, latency_runs: int = 10,
             progress: bool = False, protocol: Protocol = "crop") -> dict[str, Any]:
    """Score a checkpoint (default: the demo one) on ``data``'s test split; heatmaps by
    ``protocol`` (:mod:`gaafdex_core.metrics`; the crop is the checkpoint's input size)."""
    ds = FAHDataset.load(data, need_train=False)
    predictor = Predictor(checkpoint, device=device)
    feats = cached_features(predictor.backbone, predictor.backbone_id,
                            [im.path for im in ds.test], size=predictor.image_size, views=1,
                            cache_root=predictor.feature_cache, device=device,
                            progress=progress, desc="test features")
    task = torch.tensor([TASKS.index(im.task) for im in ds.test])
    fine, coarse, gesture, _ = heads_maps(predictor.heads, feats.keys[:, 0], task, device)
    gts = [read_gt(im) for im in ds.test]
    prior = [centred_gaussian(g.shape) for g in gts]
    crop = predictor.image_size

    def score(maps: list[np.ndarray]) -> dict[str, float]:
        return score_maps(maps, gts, protocol=protocol, crop_size=crop)

    result: dict[str, Any] = {
        "checkpoint": predictor.checkpoint.name,
        "images": len(ds.test),
        "protocol": protocol if protocol == "gt-size" else f"crop {crop}",
        "fine": score(list(fine)),
        "coarse_only_baseline": score(list(coarse)),
        "centred_prior_baseline": score(prior),
    }
    pred_g = gesture.argmax(1)
    result["gesture_accuracy"] = gesture_table(
        [(im.task, im.tool) for im in ds.test],
        [bool(p == im.gesture) for im, p in zip(ds.test, pred_g, strict=True)])
    # latency: one capture-sized image, backbone + heads, batch 1
    img = read_color(ds.test[0].path)
    times = []
    for _ in range(latency_runs + 1):
        t0 = time.perf_counter()
        predictor.maps(img, ds.test[0].task)
        times.append(time.perf_counter() - t0)
    result["latency_ms_median"] = 1000 * statistics.median(times[1:])
    result["device"] = device
    result["machine"] = machine_name(device)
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
             f"median latency {result['latency_ms_median']:.1f} ms ({result['device']}: "
             f"{result.get('machine', 'machine not recorded')})", "",
             f"Heatmaps (protocol: {result['protocol']}):", "",
             "| map | KLD ↓ | SIM ↑ | NSS ↑ | degenerate |", "| --- | --- | --- | --- | --- |"]
    for key, name in (("fine", "GAAF-Dex fine map"),
                      ("coarse_only_baseline", "coarse only (LOCATE-style)"),
                      ("centred_prior_baseline", "centred Gaussian prior")):
        s = result[key]
        lines.append(f"| {name} | {s['KLD']:.3f} | {s['SIM']:.3f} | {s['NSS']:.3f} | "
                     f"{s['degenerate']} of {s['scored'] + s['degenerate']} |")
    ga = result["gesture_accuracy"]
    lines += ["", f"Gesture accuracy (%, per task × tool; AA = mean of the cells): "
              f"AA {100 * ga['aa']:.1f} %, {100 * ga['overall']:.1f} % of all images", "",
              *format_gesture_table(ga)]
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
    preds, gts, right = [], [], []  # scored at the heatmaps' own size (records vary)
    for i, s in enumerate(chosen.samples):
        m = predictor.maps(chosen.image(i), s.task)
        preds.append(m["fine"])
        gts.append(chosen.heatmap(i))
        right.append(int(np.argmax(m["gesture_scores"])) == s.gesture_id)
    return {"checkpoint": predictor.checkpoint.name, "part": part, "records": len(chosen),
            "fine": score_maps(preds, gts, protocol="gt-size"),
            "gesture_accuracy": float(np.mean(right))}


def format_corrections(result: dict[str, Any]) -> str:
    """A one-table summary of :func:`evaluate_corrections`."""
    f = result["fine"]
    return "\n".join([
        f"Checkpoint: {result['checkpoint']} — {result['records']} corrected records "
        f"({result['part']})", "",
        "| KLD ↓ | SIM ↑ | NSS ↑ | gesture accuracy |", "| --- | --- | --- | --- |",
        f"| {f['KLD']:.3f} | {f['SIM']:.3f} | {f['NSS']:.3f} | "
        f"{100 * result['gesture_accuracy']:.1f} % |"])


def machine_name(device: str) -> str:
    """What a latency was measured on: the CPU's model name and core count (Linux's
    /proc/cpuinfo), or the CUDA device's name."""
    import os

    if device.startswith("cuda"):
        return torch.cuda.get_device_name(torch.device(device))
    name = "an unnamed CPU"
    try:
        for line in open("/proc/cpuinfo", encoding="utf-8"):
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} cores"
