"""Benchmark: proposals for many captures — one task against all six, batch sizes, the
backbone's achieved rate against the machine's own matmul rate, and 1 vs 2 workers.

``python benchmarks/predict.py [--captures 6] [--repeats 3] [--device cpu]`` with the demo
checkpoint on the embedded backbone (ViT-S/14; the demo checkpoint reads it at 224):

1. seconds per capture for one task and for all six tasks (objects found, every candidate
   scored, the grasp post-processed), each capture new to the predictor's feature LRU; and
   one task without the confidence's second opinion (``maps_agree``'s part memory);
2. backbone images/s at ``--size`` (448: the paper's crop) at batch sizes 1, 4 and 8 (fp32,
   and bf16 autocast), with the FLOPs of
   one pass counted from the shapes (the lean last block included) and the achieved GFLOP/s
   beside the measured rate of a matmul of the ViT's own MLP shape in the same precision;
3. ``gaafdex predict FOLDER --tasks all`` over the sample scenes with 1 and 2 workers.

Medians of ``--repeats``; prints Markdown tables. On a GPU: ``--device cuda``
(``benchmarks/gpu_check.sh`` runs it).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from gaafdex_core.assets import sample_scenes_dir
from gaafdex_core.batch import capture_folders, predict_folder
from gaafdex_core.capture import import_capture
from gaafdex_core.model.inference import images_keys
from gaafdex_core.objects import find_objects
from gaafdex_core.predict import Predictor
from gaafdex_core.taxonomy import TASKS


def vit_flops(dim: int, depth: int, tokens: int, patch: int, mlp: float = 4.0) -> float:
    """Multiply–adds × 2 of one image through our ViT (patch embedding, depth − 1 full
    blocks, and the last block's keys and CLS-row attention only)."""
    T, C, H = tokens, dim, int(dim * mlp)
    embed = 2 * (T - 1) * 3 * patch * patch * C
    block = 2 * T * C * 3 * C + 2 * 2 * T * T * C + 2 * T * C * C + 2 * 2 * T * C * H
    last = 2 * T * C * C + 2 * C * C + 2 * T * C
    return float(embed + (depth - 1) * block + last)


def matmul_rate(dtype: torch.dtype, device: str, m: int = 4096, k: int = 384,
                n: int = 1536, repeats: int = 20) -> float:
    """GFLOP/s of an (m×k)·(k×n) product in ``dtype`` (the MLP's shape)."""
    a = torch.randn(m, k, device=device).to(dtype)
    b = torch.randn(k, n, device=device).to(dtype)
    for _ in range(3):
        a @ b
    times = []
    for _ in range(repeats):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        t = time.perf_counter()
        a @ b
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t)
    return 2 * m * k * n / statistics.median(times) / 1e9


def per_capture(predictor: Predictor, captures: list, tasks: tuple[str, ...]) -> float:
    """Median seconds per capture (its features not yet in the LRU) for ``tasks``."""
    times = []
    for cap in captures:
        predictor.clear_features()  # a capture new to the predictor
        objs = find_objects(cap)
        t = time.perf_counter()
        for task in tasks:
            predictor.predict(cap, task, objects=objs)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--captures", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--size", type=int, default=448, help="the backbone table's input size")
    args = ap.parse_args()
    dev = args.device
    scenes = capture_folders([sample_scenes_dir()])[: args.captures]
    captures = [import_capture(p) for p in scenes]
    pred = Predictor(device=dev)
    per_capture(pred, captures[:1], ("hold",))  # warm-up
    one = statistics.median(per_capture(pred, captures, ("hold",)) for _ in range(args.repeats))
    six = statistics.median(per_capture(pred, captures, tuple(TASKS))
                            for _ in range(args.repeats))
    opinion, pred.opinion = pred.opinion, None  # the confidence's second opinion left out
    one_bare = statistics.median(per_capture(pred, captures, ("hold",))
                                 for _ in range(args.repeats))
    pred.opinion = opinion
    print(f"device {dev}, {torch.get_num_threads()} threads, checkpoint {pred.version}\n")
    print("| per capture (objects, every candidate scored, grasp) | s | × one task |")
    print("|---|---|---|")
    print(f"| one task | {one:.2f} | 1.00 |")
    print(f"| all six tasks | {six:.2f} | {six / one:.2f} |")
    print(f"| one task, without the confidence's second opinion (its part memory) | "
          f"{one_bare:.2f} | {one_bare / one:.2f} |")

    bb = pred.backbone
    size = args.size
    tokens = (size // bb.patch_size) ** 2 + 1
    flops = vit_flops(bb.dim, len(bb.blocks), tokens, bb.patch_size)
    print(f"\nbackbone: {bb.name} at {size}, {flops / 1e9:.1f} GFLOP per image\n")
    print("| precision | batch | images/s | achieved GFLOP/s | matmul GFLOP/s (MLP shape) | "
          "share |")
    print("|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for name, dtype, autocast in (("fp32", torch.float32, False),
                                  ("bf16 autocast", torch.bfloat16, True)):
        rate = matmul_rate(dtype, dev)
        for batch in (1, 4, 8):
            imgs = [rng.integers(0, 255, (size, size, 3), dtype=np.uint8) for _ in range(batch)]
            images_keys(bb, imgs, image_size=size, device=dev, autocast=autocast, batch=batch)
            times = []
            for _ in range(args.repeats):
                t = time.perf_counter()
                images_keys(bb, imgs, image_size=size, device=dev, autocast=autocast,
                            batch=batch)
                times.append(time.perf_counter() - t)
            ips = batch / statistics.median(times)
            print(f"| {name} | {batch} | {ips:.2f} | {ips * flops / 1e9:.0f} | {rate:.0f} | "
                  f"{ips * flops / 1e9 / rate:.0%} |")

    work = Path(tempfile.mkdtemp(prefix="gaafdex_predict_"))
    try:
        folders = capture_folders([sample_scenes_dir()])
        print(f"\n`gaafdex predict` over the {len(folders)} sample scenes × 6 tasks\n")
        print("| workers | items | s | items/s |\n|---|---|---|---|")
        for workers in (1, 2):
            p = Predictor(device=dev)
            out = work / f"w{workers}"
            s = predict_folder(p, folders, TASKS, out, batch_size=4, workers=workers,
                               progress=False)
            print(f"| {workers} | {s.written} | {s.seconds:.1f} | {s.written / s.seconds:.2f} |")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
