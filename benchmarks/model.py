"""Benchmark: GAAF-Dex inference latency at 448 and training throughput with/without the
feature cache.

``python benchmarks/model.py`` prints two tables (medians over repeated runs):

1. backbone (embedded ViT-S/14) + heads, batch 1, 448×448: a plain eager fp32 baseline
   next to our inference path (inference mode, bf16 autocast on the CPU), same run, same
   weights. Target: at most half the baseline's time.
2. training images/s over a small synthetic dataset at the paper's image pipeline (512 →
   random 448 crop → flip): cropping cached backbone features vs running the frozen
   backbone on every step's crops (same heads, same precision: bf16 autocast unless
   ``--fp32``), in the steady state (after a one-step warm-up of each path). Target: the
   cache at least 5× faster.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from timing import median_ms  # benchmarks/timing.py

from gaafdex_core.data.synth.dataset import generate_dataset
from gaafdex_core.io import read_color
from gaafdex_core.model.backbone import load_backbone, normalise
from gaafdex_core.model.config import TrainConfig
from gaafdex_core.model.features import backbone_outputs, crop_grid, view_image
from gaafdex_core.model.heads import GAAFDexHeads, HeadsConfig
from gaafdex_core.train import apply_step, make_optimizer, train_step
from gaafdex_core.train_data import epoch_plan, prepare


def inference_table(repeat: int) -> list[tuple[str, float]]:
    backbone = load_backbone("dinov2_vits14")
    heads = GAAFDexHeads(HeadsConfig()).eval()
    img = torch.from_numpy(np.random.default_rng(0).integers(0, 255, (1, 448, 448, 3),
                                                             dtype=np.uint8))
    task = torch.tensor([1])

    def eager_fp32() -> None:  # the plain baseline: autograd on, fp32
        x = normalise(img)
        heads.ego(backbone(x)["keys"], task)

    def ours(autocast: bool) -> None:
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16,
                                                    enabled=autocast):
            x = normalise(img)
            heads.ego(backbone(x)["keys"], task)

    base = median_ms(eager_fp32, repeat)
    return [("plain eager fp32 (baseline)", base),
            ("inference mode, fp32", median_ms(lambda: ours(False), repeat)),
            ("inference mode, bf16 autocast", median_ms(lambda: ours(True), repeat))]


def training_table(steps: int, bf16: bool, batch: int, overrides: dict
                   ) -> list[tuple[str, float]]:
    """Steady-state training images/s (1 + 3 images per sample) of the first epoch's steps
    at TrainConfig's defaults (the paper's: 512 → random 448 crops, P() 384 wide with
    BatchNorm) changed by ``overrides``: cropping the cached backbone features (as ``gaafdex
    train`` does) vs running the frozen backbone on each step's 448-pixel crops. Each path
    has an untimed warm-up step first, then ``steps`` timed steps of the same heads."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        pairs = [("press", "drill"), ("click", "mouse")]
        per_pair = max(2, -(-(steps + 1) * batch // len(pairs)))
        generate_dataset(root / "data", per_pair=per_pair, seed=0, pairs=pairs, progress=False)
        cfg = TrainConfig(data=str(root / "data"), out=str(root / "run"), epochs=1,
                          batch_size=batch, cache=str(root / "cache"), progress=False,
                          bf16=bf16, val_every=min(10, per_pair), **overrides)
        data, backbone = prepare(cfg)  # the cache is filled once, outside the timing
        patch = backbone.patch_size
        side = (data.full[0] * patch, data.full[1] * patch)
        px = data.crop * patch

        def crops(images: list, views: torch.Tensor, offsets: torch.Tensor) -> list:
            out = []
            for im, v, (ox, oy) in zip(images, views.tolist(), offsets.tolist(), strict=True):
                full = view_image(read_color(im.path), side, int(v))
                out.append(np.ascontiguousarray(full[oy * patch:oy * patch + px,
                                                     ox * patch:ox * patch + px]))
            return out

        def live_features(plan: dict, idx: torch.Tensor) -> tuple[torch.Tensor, ...]:
            xi = plan["exo_idx"][idx].reshape(-1)
            xv, xo = plan["exo_view"][idx].reshape(-1), plan["exo_crop"][idx].reshape(-1, 2)
            ego = crops([data.ego[int(i)] for i in idx], plan["ego_view"][idx],
                        plan["ego_crop"][idx])
            exo = crops([data.exo[int(i)] for i in xi], xv, xo)
            ego_keys, ego_att = backbone_outputs(backbone, ego, cfg.device, autocast=bf16)
            exo_keys, _ = backbone_outputs(backbone, exo, cfg.device, autocast=bf16)
            return ego_keys, ego_att, exo_keys, crop_grid(data.exo_roi[xi, xv], xo, data.crop)

        rows = []
        for cached in (True, False):
            torch.manual_seed(0)
            heads = GAAFDexHeads(HeadsConfig(dim=backbone.dim, width=cfg.width, norm=cfg.norm,
                                             gesture_head=cfg.gesture_head))
            heads = heads.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
            opt = make_optimizer(heads, cfg)
            plan = epoch_plan(data, cfg, 0)
            order = plan["order"]
            batches = [order[k:k + batch] for k in range(0, len(order), batch)][:steps + 1]
            t0 = 0.0
            for k, idx in enumerate(batches):
                if k == 1:
                    t0 = time.perf_counter()
                feats = None if cached else live_features(plan, idx)
                apply_step(opt, train_step(heads, heads, data, plan, idx, cfg, 1,
                                           features=feats))
            seconds = time.perf_counter() - t0
            rows.append(("with the feature cache" if cached else "backbone every step",
                         (len(batches) - 1) * batch * (1 + cfg.num_exo) / seconds))
        return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--steps", type=int, default=8)
    parser.add_argument("--batch", type=int, default=4, help="egocentric images per step")
    parser.add_argument("--width", type=int, default=TrainConfig.width,
                        help="conv width of P()")
    parser.add_argument("--image-size", type=int, default=TrainConfig.image_size)
    parser.add_argument("--resize", type=int, default=TrainConfig.resize)
    parser.add_argument("--fp32", action="store_true", help="train without bf16 autocast")
    args = parser.parse_args()
    torch.manual_seed(0)
    rows = inference_table(args.repeat)
    base = rows[0][1]
    print(f"{'inference, 448×448, batch 1 (CPU)':36s} {'median ms':>10s} {'× baseline':>11s}")
    print("-" * 59)
    for name, ms in rows:
        print(f"{name:36s} {ms:10.1f} {ms / base:11.2f}")
    train_rows = training_table(args.steps, not args.fp32, args.batch,
                                {"width": args.width, "image_size": args.image_size,
                                 "resize": args.resize})
    print()
    mode = "fp32" if args.fp32 else "bf16"
    name = f"training {args.resize}→{args.image_size}, {args.width} wide, {mode}"
    print(f"{name:36s} {'images/s':>10s} {'speed-up':>11s}")
    print("-" * 59)
    slow = train_rows[1][1]
    for name, ips in train_rows:
        print(f"{name:36s} {ips:10.1f} {ips / slow:11.1f}")


if __name__ == "__main__":
    main()
