"""Benchmark: GAAF-Dex inference latency at 448 and training throughput with/without the
feature cache.

``python benchmarks/model.py`` prints two tables (medians over repeated runs):

1. backbone (embedded ViT-S/14) + heads, batch 1, 448×448: a plain eager fp32 baseline
   next to our inference path (inference mode, bf16 autocast on the CPU), same run, same
   weights. Target: at most half the baseline's time.
2. training images/s over a small synthetic dataset, reading cached backbone features vs
   running the frozen backbone every step (same heads, same precision: bf16 autocast unless
   ``--fp32``), in the steady state (after a one-step warm-up of each path). Target: the
   cache at least 10× faster.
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
from gaafdex_core.model.features import backbone_outputs, view_image
from gaafdex_core.model.heads import GAAFDexHeads, HeadsConfig
from gaafdex_core.train import TrainConfig, apply_step, epoch_plan, prepare, train_step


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


def training_table(steps: int, width: int, bf16: bool, batch: int = 4
                   ) -> list[tuple[str, float]]:
    """Steady-state training images/s (1 + 3 images per sample) of the first epoch's steps:
    reading cached backbone features (as ``gaafdex train`` does) vs running the frozen
    backbone on each step's images. Each path has an untimed warm-up step first (first-call
    kernel set-up), then ``steps`` timed steps of the same heads and optimiser."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        pairs = [("press", "drill"), ("click", "mouse")]
        generate_dataset(root / "data", per_pair=-(-(steps + 1) * batch // len(pairs)),
                         seed=0, pairs=pairs, progress=False)
        cfg = TrainConfig(data=str(root / "data"), out=str(root / "run"), epochs=1,
                          batch_size=batch, cache=str(root / "cache"), progress=False,
                          width=width, bf16=bf16)
        data, backbone = prepare(cfg)  # the cache is filled once, outside the timing
        grid = cfg.image_size // backbone.patch_size

        def live_features(plan: dict, idx: torch.Tensor) -> tuple[torch.Tensor, ...]:
            ego = [view_image(read_color(data.ego[int(i)].path), cfg.image_size, int(v))
                   for i, v in zip(idx, plan["ego_view"][idx], strict=True)]
            exo = [view_image(read_color(data.exo[int(i)].path), cfg.image_size, int(v))
                   for i, v in zip(plan["exo_idx"][idx].reshape(-1),
                                   plan["exo_view"][idx].reshape(-1), strict=True)]
            ego_keys, ego_sal = backbone_outputs(backbone, ego, cfg.device, autocast=bf16)
            exo_keys, _ = backbone_outputs(backbone, exo, cfg.device, autocast=bf16)
            return ego_keys, ego_sal, exo_keys

        rows = []
        for cached in (True, False):
            torch.manual_seed(0)
            heads = GAAFDexHeads(HeadsConfig(dim=backbone.dim, width=width))
            heads = heads.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
            opt = torch.optim.AdamW(heads.parameters(), lr=cfg.lr)
            plan = epoch_plan(data, cfg, 0)
            order = plan["order"]
            batches = [order[k:k + batch] for k in range(0, len(order), batch)][:steps + 1]
            t0 = 0.0
            for k, idx in enumerate(batches):
                if k == 1:
                    t0 = time.perf_counter()
                feats = None if cached else live_features(plan, idx)
                apply_step(opt, train_step(heads, heads, data, plan, idx, cfg, 0, grid,
                                           features=feats))
            seconds = time.perf_counter() - t0
            rows.append(("with the feature cache" if cached else "backbone every step",
                         (len(batches) - 1) * batch * (1 + cfg.num_exo) / seconds))
        return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--steps", type=int, default=8)
    parser.add_argument("--width", type=int, default=TrainConfig.width,
                        help="conv width of the heads")
    parser.add_argument("--fp32", action="store_true", help="train without bf16 autocast")
    args = parser.parse_args()
    torch.manual_seed(0)
    rows = inference_table(args.repeat)
    base = rows[0][1]
    print(f"{'inference, 448×448, batch 1 (CPU)':36s} {'median ms':>10s} {'× baseline':>11s}")
    print("-" * 59)
    for name, ms in rows:
        print(f"{name:36s} {ms:10.1f} {ms / base:11.2f}")
    train_rows = training_table(args.steps, args.width, not args.fp32)
    print()
    mode = "fp32" if args.fp32 else "bf16"
    print(f"{f'training ({args.width} wide, {mode}), CPU':36s} {'images/s':>10s} "
          f"{'speed-up':>11s}")
    print("-" * 59)
    slow = train_rows[1][1]
    for name, ips in train_rows:
        print(f"{name:36s} {ips:10.1f} {ips / slow:11.1f}")


if __name__ == "__main__":
    main()
