"""Training GAAF-Dex's heads on an FAH-layout dataset over cached backbone features.

Per step, for B egocentric images: E exocentric images of the same task (the same tool when
there are), each in a random cached view. Losses (DESIGN.md §5): task cross-entropy on the
exocentric, coarse-egocentric and fine branches; the cosine-margin loss (α) of the coarse
embedding to PartSelect's prototype and of the fine embedding to the fingertip prototype,
from epoch ``proto_from_epoch`` on; the concentration loss (λ) of both egocentric maps; the
gesture cross-entropy.

Fine-tuning from operators' corrections (``corrections``, a review export; with ``init``):
each step also takes a batch of the export's accepted and corrected records (its held-out
part left out) and adds, weighted by ``correction_weight``, the KLD loss of the fine task
map to the corrected heatmap (pooled to the feature grid; :func:`heatmap_kld_loss`) and the
gesture cross-entropy to the corrected gesture. The weakly supervised data keeps every
other loss, which keeps the rest of the model from drifting.

Reproducible: every epoch's shuffling and picks come from a generator seeded by (seed, epoch),
so a run resumed from a checkpoint ends where an uninterrupted one does. Multi-process with
``torchrun`` (DistributedDataParallel, gloo on the CPU, NCCL on CUDA): each process takes
every WORLD_SIZE-th batch of the same epoch plan; process 0 writes the checkpoints.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from gaafdex_core.data.corrections import CorrectionSet
from gaafdex_core.data.fah import FAHDataset, FAHImage, read_gt, read_landmarks
from gaafdex_core.errors import InputError
from gaafdex_core.funcfinger import FuncExtractConfig, func_extract
from gaafdex_core.io import read_color, write_json
from gaafdex_core.losses import concentration_loss, heatmap_kld_loss, prototype_loss, task_ce
from gaafdex_core.metrics import score_maps
from gaafdex_core.model.backbone import ViT, cache_dir, load_backbone
from gaafdex_core.model.checkpoint import (
    load_checkpoint,
    load_optimizer_state,
    save_checkpoint,
)
from gaafdex_core.model.config import TrainConfig
from gaafdex_core.model.features import FeatureSet, cached_features, view_points
from gaafdex_core.model.heads import GAAFDexHeads, HeadsConfig, fine_prototype, part_select
from gaafdex_core.model.inference import heads_maps
from gaafdex_core.taxonomy import TASKS


@dataclass
class TrainData:
    """The dataset's labels and cached features."""

    exo: list[FAHImage]
    ego: list[FAHImage]
    test: list[FAHImage]
    exo_feats: FeatureSet
    ego_feats: FeatureSet
    test_feats: FeatureSet
    exo_tips: torch.Tensor  # N_exo×V×2 feature-grid coords, NaN without a hand
    exo_task: torch.Tensor
    ego_task: torch.Tensor
    ego_gesture: torch.Tensor
    partners: list[np.ndarray] = field(default_factory=list)  # exo candidates per ego image
    corr_keys: torch.Tensor | None = None  # N×C×h×w corrections' features (view 0)
    corr_task: torch.Tensor | None = None
    corr_heat: torch.Tensor | None = None  # N×h×w corrected heatmaps on the feature grid
    corr_gesture: torch.Tensor | None = None


def _rank_world() -> tuple[int, int]:
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _tips(exo: list[FAHImage], cfg: TrainConfig, patch: int) -> torch.Tensor:
    out = torch.full((len(exo), cfg.views, 2), float("nan"))
    fx = FuncExtractConfig(tau_deg=cfg.tau_deg, roi_radius_frac=cfg.roi_radius_frac)
    for i, im in enumerate(exo):
        lm = read_landmarks(im.landmarks_path)
        if lm is None:
            continue
        ff = func_extract(lm, fx)
        if ff.tip is None:
            continue
        h, w = read_color(im.path).shape[:2]
        wh = (w, h)
        for v in range(cfg.views):
            out[i, v] = torch.from_numpy(view_points(np.array(ff.tip[:2]), wh, cfg.image_size,
                                                     v, patch))
    return out


def prepare(cfg: TrainConfig, backbone: ViT | None = None) -> tuple[TrainData, ViT]:
    """Scan the dataset and compute (or read) the backbone features of every view."""
    ds = FAHDataset.load(cfg.data)
    backbone = backbone or load_backbone(cfg.backbone, cfg.backbone_weights).to(cfg.device)
    backbone_id = f"{cfg.backbone}:{cfg.backbone_weights or 'embedded'}"
    root = Path(cfg.cache) if cfg.cache else cache_dir() / "features"
    rank, world = _rank_world()

    def feats(images: list[FAHImage], views: int, desc: str) -> FeatureSet:
        paths = [im.path for im in images]
        if world > 1 and rank != 0:
            dist.barrier()  # process 0 computes first
        f = cached_features(backbone, backbone_id, paths, size=cfg.image_size, views=views,
                            cache_root=root, device=cfg.device,
                            progress=cfg.progress and rank == 0, desc=desc)
        if world > 1 and rank == 0:
            dist.barrier()
        return f

    data = TrainData(
        ds.exo, ds.ego, ds.test,
        feats(ds.exo, cfg.views, "exocentric features"),
        feats(ds.ego, cfg.views, "egocentric features"),
        feats(ds.test, 1, "test features"),
        _tips(ds.exo, cfg, backbone.patch_size),
        torch.tensor([TASKS.index(im.task) for im in ds.exo]),
        torch.tensor([TASKS.index(im.task) for im in ds.ego]),
        torch.tensor([im.gesture for im in ds.ego]),
    )
    by_pair: dict[tuple[str, str], list[int]] = {}
    by_task: dict[str, list[int]] = {}
    for i, im in enumerate(ds.exo):
        by_pair.setdefault((im.task, im.tool), []).append(i)
        by_task.setdefault(im.task, []).append(i)
    for im in ds.ego:
        cand = by_pair.get((im.task, im.tool)) or by_task.get(im.task)
        if not cand:
            raise InputError(ds.root, f"exocentric/{im.task}",
                             "exocentric images for every egocentric task", "none")
        data.partners.append(np.asarray(cand))
    if cfg.corrections:
        _add_corrections(data, cfg, feats, cfg.image_size // backbone.patch_size)
    return data, backbone


def _add_corrections(data: TrainData, cfg: TrainConfig, feats, grid: int) -> None:
    """The export's training part: features, tasks, heatmaps pooled to the grid, gestures."""
    import cv2

    assert cfg.corrections is not None
    train_part, held = CorrectionSet.load(cfg.corrections, quiet=not cfg.progress).split(
        cfg.holdout_every)
    if not len(train_part):
        raise InputError(cfg.corrections, "records", "accepted or corrected records to train "
                         "on (after the held-out part)", "none")
    if cfg.progress:
        print(f"corrections: {len(train_part)} for training, {len(held)} held out")
    images = [FAHImage(s.image_path, s.task, s.tool or "unknown") for s in train_part.samples]
    data.corr_keys = feats(images, 1, "correction features").keys[:, 0]
    data.corr_task = torch.tensor([TASKS.index(s.task) for s in train_part.samples])
    data.corr_heat = torch.from_numpy(np.stack([
        cv2.resize(train_part.heatmap(i), (grid, grid), interpolation=cv2.INTER_AREA)
        for i in range(len(train_part))])).float()
    data.corr_gesture = torch.tensor([s.gesture_id for s in train_part.samples])


def epoch_plan(data: TrainData, cfg: TrainConfig, epoch: int) -> dict[str, torch.Tensor]:
    """The epoch's order, views and exocentric picks, the same on every process."""
    g = torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)
    n = len(data.ego)
    order = torch.randperm(n, generator=g)
    ego_view = torch.randint(cfg.views, (n,), generator=g)
    exo_view = torch.randint(cfg.views, (n, cfg.num_exo), generator=g)
    pick = torch.rand((n, cfg.num_exo), generator=g)
    exo_idx = torch.stack([torch.from_numpy(data.partners[i][
        (pick[i] * len(data.partners[i])).long().clamp_max(len(data.partners[i]) - 1).numpy()])
        for i in range(n)])
    plan = {"order": order, "ego_view": ego_view, "exo_view": exo_view, "exo_idx": exo_idx,
            "kmeans_seed": torch.randint(2**31 - 1, (1,), generator=g)}
    if data.corr_keys is not None:
        plan["corr_order"] = torch.randperm(len(data.corr_keys), generator=g)
    return plan


def correction_batch(plan: dict, step: int, size: int) -> torch.Tensor:
    """The step's correction indices: consecutive slices of the epoch's order, wrapping."""
    order = plan["corr_order"]
    return order[(torch.arange(size) + step * size) % len(order)]


def batch_features(data: TrainData, plan: dict, idx: torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A batch's cached backbone outputs: egocentric keys and saliency (B×C×h×w, B×h×w) in
    the epoch's views, and its exocentric partners' keys ((B·E)×C×h×w)."""
    ev = plan["ego_view"][idx]
    xi, xv = plan["exo_idx"][idx], plan["exo_view"][idx]
    return (data.ego_feats.keys[idx, ev].float(), data.ego_feats.saliency[idx, ev].float(),
            data.exo_feats.keys[xi.reshape(-1), xv.reshape(-1)].float())


def train_step(model: torch.nn.Module, heads: GAAFDexHeads, data: TrainData, plan: dict,
               idx: torch.Tensor, cfg: TrainConfig, epoch: int, grid: int,
               corr_idx: torch.Tensor | None = None,
               features: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
               ) -> dict[str, torch.Tensor]:
    """The losses of one batch of egocentric images ``idx`` (and of corrections
    ``corr_idx``); ``features`` are the batch's :func:`batch_features` (read from the cache
    when not given)."""
    dev = cfg.device
    B, E = len(idx), cfg.num_exo
    task = data.ego_task[idx].to(dev)
    xi, xv = plan["exo_idx"][idx], plan["exo_view"][idx]
    ego_keys, ego_sal, exo_keys = (t.to(dev) for t in (features or batch_features(data, plan,
                                                                                   idx)))
    device_type = "cuda" if dev.startswith("cuda") else "cpu"
    ego_keys = ego_keys.contiguous(memory_format=torch.channels_last)
    exo_keys = exo_keys.contiguous(memory_format=torch.channels_last)
    with torch.autocast(device_type, dtype=torch.bfloat16, enabled=cfg.bf16):
        ego, exo = model(ego_keys, task, exo_keys)
    assert exo is not None
    ego = {k: v.float() for k, v in ego.items()}
    exo = {k: v.float() for k, v in exo.items()}
    losses = {
        "exo_ce": task_ce(exo["logits"], task.repeat_interleave(E)),
        "coarse_ce": task_ce(ego["coarse_logits"], task),
        "fine_ce": task_ce(ego["fine_logits"], task),
        "gesture_ce": torch.nn.functional.cross_entropy(
            ego["gesture_logits"], data.ego_gesture[idx].to(dev), ignore_index=-1),
        "concentration": cfg.lam * (concentration_loss(ego["coarse_task_cam"]) +
                                    concentration_loss(ego["fine_task_cam"])),
    }
    if epoch >= cfg.proto_from_epoch:
        g = torch.Generator(device="cpu").manual_seed(int(plan["kmeans_seed"]) + int(idx[0]))
        exo_proj = exo["proj"].reshape(B, E, *exo["proj"].shape[1:])
        exo_cam = exo["cam"].reshape(B, E, *exo["cam"].shape[1:])
        coarse, fine, fine_rows = [], [], []
        tips = data.exo_tips[xi.reshape(-1), xv.reshape(-1)].reshape(B, E, 2)
        radius = cfg.roi_radius_frac * grid
        for b in range(B):
            t = int(task[b])
            coarse.append(part_select(exo_proj[b].cpu(), exo_cam[b, :, t].cpu(),
                                      ego["proj"][b].cpu(), ego_sal[b].cpu(), k=cfg.kmeans_k,
                                      generator=g).to(dev))
            fp = fine_prototype(exo_proj[b], tips[b].to(dev), radius)
            if fp is not None:
                fine.append(fp)
                fine_rows.append(b)
        losses["proto_coarse"] = prototype_loss(ego["coarse_emb"], torch.stack(coarse),
                                                cfg.alpha)
        if fine:
            losses["proto_fine"] = prototype_loss(ego["fine_emb"][fine_rows],
                                                  torch.stack(fine), cfg.alpha)
    if corr_idx is not None:
        assert data.corr_keys is not None and data.corr_task is not None
        assert data.corr_heat is not None and data.corr_gesture is not None
        keys = data.corr_keys[corr_idx].float().to(dev).contiguous(
            memory_format=torch.channels_last)
        with torch.autocast(device_type, dtype=torch.bfloat16, enabled=cfg.bf16):
            out = heads.ego(keys, data.corr_task[corr_idx].to(dev))
        w = cfg.correction_weight
        losses["corr_fine"] = w * heatmap_kld_loss(out["fine_task_cam"].float(),
                                                   data.corr_heat[corr_idx].to(dev))
        losses["corr_gesture"] = w * torch.nn.functional.cross_entropy(
            out["gesture_logits"].float(), data.corr_gesture[corr_idx].to(dev))
    return losses


def apply_step(opt: torch.optim.Optimizer, losses: dict[str, torch.Tensor]
               ) -> dict[str, float]:
    """One optimiser step on the sum of ``losses``; returns each loss and the total."""
    total = sum(losses.values(), torch.zeros(()))
    opt.zero_grad(set_to_none=True)
    total.backward()
    opt.step()
    return {**{k: float(v.detach()) for k, v in losses.items()}, "total": float(total.detach())}


def evaluate_heads(heads: GAAFDexHeads, data: TrainData, cfg: TrainConfig
                   ) -> dict[str, float]:
    """Fine-map KLD/SIM/NSS and gesture accuracy on the test split (during training)."""
    task = torch.tensor([TASKS.index(im.task) for im in data.test])
    fine, _, gesture = heads_maps(heads, data.test_feats.keys[:, 0], task, cfg.device)
    gts = [read_gt(im) for im in data.test]
    scores = score_maps(list(fine), gts)
    want = np.array([im.gesture for im in data.test])
    scores["gesture_acc"] = float(np.mean(gesture.argmax(1) == want))
    return scores


def train(cfg: TrainConfig, *, resume: bool = False, init: str | None = None
          ) -> dict[str, Any]:
    """Run (or resume) training; returns the last epoch's log entry. ``cfg`` is not changed:
    the run's own settings (the device of this process, the width of ``init``'s heads) are
    a copy of it, which the checkpoints record."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if cfg.device.startswith("cuda") else "gloo")
        if cfg.device.startswith("cuda"):
            cfg = replace(cfg, device=f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}")
    rank, world = _rank_world()
    if world > 1 and cfg.corrections:
        raise InputError(cfg.corrections, "--corrections", "a single-process run (fine-tuning "
                         "on corrections is small; run it without torchrun)", f"{world} processes")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    data, backbone = prepare(cfg)
    grid = cfg.image_size // backbone.patch_size
    torch.manual_seed(cfg.seed)
    init_ck = load_checkpoint(init, device=cfg.device) if init else None
    if init_ck is not None:  # the heads keep the checkpoint's shape
        cfg = replace(cfg, width=init_ck.heads.config.width)
    heads = GAAFDexHeads(HeadsConfig(dim=backbone.dim, width=cfg.width)).to(cfg.device)
    heads = heads.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    if init_ck is not None:
        heads.load_state_dict(init_ck.heads.state_dict())
    opt = torch.optim.AdamW(heads.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    start, best = 0, float("inf")
    last_file = out / "last.json"
    if resume:
        if not last_file.exists():
            raise InputError(last_file, None, "a run folder with a last.json to resume from",
                             "no such file")
        stem = out / json.loads(last_file.read_text())["last"]
        ck = load_checkpoint(stem, device=cfg.device)
        heads.load_state_dict(ck.heads.state_dict())
        load_optimizer_state(stem, opt)
        start, best = int(ck.meta["epoch"]) + 1, float(ck.meta.get("best_kld", best))
    model = heads
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel

        model = DistributedDataParallel(heads)
    entry: dict[str, Any] = {}
    for epoch in range(start, cfg.epochs):
        t0 = time.perf_counter()
        plan = epoch_plan(data, cfg, epoch)
        order = plan["order"]
        batches = [order[i:i + cfg.batch_size] for i in range(0, len(order), cfg.batch_size)]
        batches = batches[: len(batches) - len(batches) % world] if world > 1 else batches
        mine = batches[rank::world]
        heads.train()
        sums: dict[str, float] = {}
        bar = None
        if cfg.progress and rank == 0:
            from tqdm import tqdm

            bar = tqdm(total=len(mine), desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="step")
        t_steps = time.perf_counter()
        for step, idx in enumerate(mine):
            cidx = (correction_batch(plan, step * world + rank, cfg.correction_batch)
                    if data.corr_keys is not None else None)
            losses = train_step(model, heads, data, plan, idx, cfg, epoch, grid, cidx)
            values = apply_step(opt, losses)
            for k, v in values.items():
                sums[k] = sums.get(k, 0.0) + v
            if bar is not None:
                bar.update()
                bar.set_postfix(loss=f"{values['total']:.3f}")
        step_time = time.perf_counter() - t_steps
        if bar is not None:
            bar.close()
        heads.eval()
        metrics = evaluate_heads(heads, data, cfg)
        train_time = time.perf_counter() - t0
        entry = {"epoch": epoch, "losses": {k: v / max(1, len(mine)) for k, v in sums.items()},
                 "test": metrics, "seconds": train_time,
                 "images_per_s": len(mine) * cfg.batch_size * (1 + cfg.num_exo) / step_time}
        if rank == 0:
            best = min(best, metrics["KLD"])
            meta = {"epoch": epoch, "best_kld": best, "metrics": metrics,
                    "train_config": asdict(cfg)}
            stem = save_checkpoint(out / f"epoch_{epoch:03d}", heads, backbone=cfg.backbone,
                                   image_size=cfg.image_size, meta=meta, optimizer=opt)
            if metrics["KLD"] <= best:
                save_checkpoint(out / "best", heads, backbone=cfg.backbone,
                                image_size=cfg.image_size, meta=meta)
            write_json(out / "last.json", {"last": stem.name})
            with open(out / "log.jsonl", "a") as f:
                f.write(json.dumps(entry) + "\n")
            if cfg.progress:
                print(f"epoch {epoch + 1}: loss {entry['losses'].get('total', 0):.3f}, "
                      f"test KLD {metrics['KLD']:.3f} SIM {metrics['SIM']:.3f} "
                      f"NSS {metrics['NSS']:.3f} gesture {metrics['gesture_acc']:.2f}")
    if world > 1:
        dist.barrier()
    return entry
