"""Training GAAF-Dex's heads on an FAH-layout dataset over cached backbone features.

Per step, for B egocentric images: E exocentric images of the same task (the same tool when
there are), each in a random cached view and random crop (:mod:`gaafdex_core.train_data`).
Losses (DESIGN.md §5): task cross-entropy on the exocentric, coarse-egocentric and fine
branches; L_cos, the cosine-margin loss (α) of the coarse embedding MAP(P_ego, F_ego) to
PartSelect's prototype and of the fine embedding to the fingertip prototype, from epoch
``proto_from_epoch`` on, in the feature space ``proto_space`` (the default: the paper's frozen
backbone keys less the key projection's bias, without which L_cos is zero by construction);
the concentration loss (λc) of both egocentric maps; the gesture
cross-entropy. The checkpoint kept as ``best`` is the one with the lowest validation loss
(the weakly supervised losses — task and gesture cross-entropy — on held-out training
images): the test split is only ever evaluated, never used to choose.

Fine-tuning from operators' corrections (``corrections``, a review export; with ``init``):
each step also takes a batch of the export's accepted and corrected records (its held-out
part left out) and adds, weighted by ``correction_weight``, the KLD loss of the fine task
map to the corrected heatmap (pooled to the feature grid; :func:`heatmap_kld_loss`) and the
gesture cross-entropy to the corrected gesture. The weakly supervised data keeps every
other loss, which keeps the rest of the model from drifting.

Negative crops (``negatives``, ours: :mod:`gaafdex_core.data.synth.negatives`): each step also
takes a batch of crops of objects that are not tools and adds, weighted by
``negative_weight``, the outlier-exposure loss of both egocentric branches' task logits (their
cross-entropy to the uniform distribution over the tasks), so that scoring an object's
candidates for a task (prediction with no object named) does not find a box confident.

Reproducible: every epoch's shuffling and picks come from a generator seeded by (seed, epoch),
so a run resumed from a checkpoint ends where an uninterrupted one does. Multi-process with
``torchrun`` (DistributedDataParallel, gloo on the CPU, NCCL on CUDA): each process takes
every WORLD_SIZE-th batch of the same epoch plan; process 0 writes the checkpoints.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from gaafdex_core.data.fah import read_gt
from gaafdex_core.errors import InputError
from gaafdex_core.io import write_json
from gaafdex_core.losses import (
    class_concentration_loss,
    concentration_loss,
    heatmap_kld_loss,
    outlier_exposure_loss,
    prototype_loss,
    task_ce,
)
from gaafdex_core.metrics import score_maps
from gaafdex_core.model.checkpoint import (
    check_device,
    load_checkpoint,
    load_optimizer_state,
    save_checkpoint,
)
from gaafdex_core.model.config import LOCATE_STEP_EPOCHS, LOCATE_STEP_GAMMA, TrainConfig
from gaafdex_core.model.heads import GAAFDexHeads, HeadsConfig
from gaafdex_core.model.inference import heads_maps
from gaafdex_core.model.prototypes import fine_prototype, locate_saliency, part_select
from gaafdex_core.taxonomy import TASKS
from gaafdex_core.train_data import (
    TrainData,
    batch_features,
    epoch_plan,
    extra_batch,
    prepare,
    rank_world,
)


def train_step(model: torch.nn.Module, heads: GAAFDexHeads, data: TrainData, plan: dict,
               idx: torch.Tensor, cfg: TrainConfig, epoch: int,
               corr_idx: torch.Tensor | None = None,
               features: tuple[torch.Tensor, ...] | None = None,
               neg_idx: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """The losses of one batch of egocentric images ``idx`` (and of corrections
    ``corr_idx``, of negative crops ``neg_idx``); ``features`` are the batch's
    :func:`batch_features` (read from the cache when not given)."""
    dev = cfg.device
    B, E = len(idx), cfg.num_exo
    task = data.ego_task[idx].to(dev)
    ego_keys, ego_att, exo_keys, exo_roi = (t.to(dev) for t in (
        features or batch_features(data, plan, idx)))
    device_type = "cuda" if dev.startswith("cuda") else "cpu"
    ego_keys = ego_keys.contiguous(memory_format=torch.channels_last)
    exo_keys = exo_keys.contiguous(memory_format=torch.channels_last)
    with torch.autocast(device_type, dtype=torch.bfloat16, enabled=cfg.bf16):
        ego, exo = model(ego_keys, task, exo_keys)
    assert exo is not None
    ego = {k: v.float() for k, v in ego.items()}
    exo = {k: v.float() for k, v in exo.items()}
    if cfg.concentration == "all-classes":
        concentration = (class_concentration_loss(ego["coarse_cam"])
                         + class_concentration_loss(ego["fine_cam"]))
    else:
        concentration = (concentration_loss(ego["coarse_task_cam"])
                         + concentration_loss(ego["fine_task_cam"]))
    losses = {
        "exo_ce": task_ce(exo["logits"], task.repeat_interleave(E)),
        "coarse_ce": task_ce(ego["coarse_logits"], task),
        "fine_ce": task_ce(ego["fine_logits"], task),
        "gesture_ce": torch.nn.functional.cross_entropy(
            ego["gesture_logits"], data.ego_gesture[idx].to(dev), ignore_index=-1),
        "concentration": cfg.lam * concentration,
    }
    if epoch >= cfg.proto_from_epoch:
        g = torch.Generator(device="cpu").manual_seed(int(plan["kmeans_seed"]) + int(idx[0]))
        if cfg.proto_space == "frozen":  # the paper's letter: the backbone's keys as they are
            ego_space, exo_space = ego_keys.float(), exo_keys.float()
        elif cfg.proto_space == "frozen-centred":  # the default: the keys less the key bias
            assert data.key_bias is not None
            bias = data.key_bias.to(dev)[None, :, None, None]
            ego_space, exo_space = ego_keys.float() - bias, exo_keys.float() - bias
        else:
            ego_space, exo_space = ego["proj"], exo["proj"]
        exo_space = exo_space.reshape(B, E, *exo_space.shape[1:])
        exo_cam = exo["cam"].reshape(B, E, *exo["cam"].shape[1:])
        roi = exo_roi.reshape(B, E, *exo_roi.shape[1:])
        sal = (locate_saliency(ego_att, cfg.backbone) if cfg.part_select == "locate"
               else ego_att.mean(1))
        coarse_emb = torch.einsum("bchw,bhw->bc", ego_space, ego["coarse_w"])
        fine_emb = torch.einsum("bchw,bhw->bc", ego_space, ego["fine_w"])
        coarse, coarse_rows, fine, fine_rows = [], [], [], []
        for b in range(B):
            t = int(task[b])
            cp = part_select(exo_space[b].cpu(), exo_cam[b, :, t].detach().cpu(),
                             ego_space[b].cpu(), sal[b].cpu(), k=cfg.kmeans_k,
                             mode=cfg.part_select,  # type: ignore[arg-type]
                             kmeans_iters=cfg.kmeans_iters, kmeans_init=cfg.kmeans_init,
                             generator=g)
            if cp is not None:
                coarse.append(cp.to(dev))
                coarse_rows.append(b)
            fp = fine_prototype(exo_space[b], roi[b])
            if fp is not None:
                fine.append(fp)
                fine_rows.append(b)
        if coarse:
            losses["proto_coarse"] = prototype_loss(coarse_emb[coarse_rows],
                                                    torch.stack(coarse), cfg.alpha)
        if fine:
            losses["proto_fine"] = prototype_loss(fine_emb[fine_rows], torch.stack(fine),
                                                  cfg.alpha)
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
    if neg_idx is not None:
        assert data.neg_keys is not None
        keys = data.neg_keys[neg_idx].float().to(dev).contiguous(
            memory_format=torch.channels_last)
        with torch.autocast(device_type, dtype=torch.bfloat16, enabled=cfg.bf16):
            out = heads.ego(keys, torch.zeros(len(neg_idx), dtype=torch.long, device=dev))
        losses["negative_oe"] = cfg.negative_weight * (
            outlier_exposure_loss(out["coarse_logits"].float())
            + outlier_exposure_loss(out["fine_logits"].float()))
    return losses


#: the heads' layers LOCATE's optimiser speeds up (its ``fc`` layers: the shared MLP and the
#: classifiers; here also the gesture head, GAAF-Dex's FC)
LOCATE_LAST_LAYERS = ("proj.fc1", "proj.fc2", "coarse_cls", "fine_cls", "gesture")


def make_optimizer(heads: GAAFDexHeads, cfg: TrainConfig) -> torch.optim.Optimizer:
    """``locate``: LOCATE's SGD — Nesterov momentum 0.9, four groups (other weights 1×, other
    biases 2×, the :data:`LOCATE_LAST_LAYERS` weights 10× and biases 20× the learning rate),
    each group's ``lr_scale`` kept for :func:`set_epoch_lr`; ``sgd``: one plain group,
    momentum 0.9; ``adamw``: ours."""
    if cfg.optimizer == "locate":
        groups: dict[tuple[bool, bool], list[torch.nn.Parameter]] = {
            (last, bias): [] for last in (False, True) for bias in (False, True)}
        for name, p in heads.named_parameters():
            last = name.startswith(LOCATE_LAST_LAYERS)
            groups[(last, name.endswith("bias"))].append(p)
        scale = {(False, False): 1.0, (False, True): 2.0, (True, False): 10.0,
                 (True, True): 20.0}
        return torch.optim.SGD([{"params": ps, "lr": cfg.lr * scale[k], "lr_scale": scale[k]}
                                for k, ps in groups.items() if ps],
                               lr=cfg.lr, momentum=0.9, nesterov=True,
                               weight_decay=cfg.weight_decay)
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(heads.parameters(), lr=cfg.lr, momentum=0.9,
                               weight_decay=cfg.weight_decay)
    return torch.optim.AdamW(heads.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)


def set_epoch_lr(opt: torch.optim.Optimizer, cfg: TrainConfig, epoch: int) -> None:
    """LOCATE's step schedule for ``locate`` (÷10 every 5 epochs: a function of the epoch,
    so a resumed run is on it too); the other optimisers keep their rate."""
    if cfg.optimizer != "locate":
        return
    decay = LOCATE_STEP_GAMMA ** (epoch // LOCATE_STEP_EPOCHS)
    for group in opt.param_groups:
        group["lr"] = cfg.lr * group.get("lr_scale", 1.0) * decay


def apply_step(opt: torch.optim.Optimizer, losses: dict[str, torch.Tensor]
               ) -> dict[str, float]:
    """One optimiser step on the sum of ``losses``; returns each loss and the total."""
    total = sum(losses.values(), torch.zeros(()))
    opt.zero_grad(set_to_none=True)
    total.backward()
    opt.step()
    return {**{k: float(v.detach()) for k, v in losses.items()}, "total": float(total.detach())}


@torch.no_grad()
def validation_loss(heads: GAAFDexHeads, data: TrainData, cfg: TrainConfig) -> float:
    """The weakly supervised losses on the validation images (what ``best`` is chosen by):
    coarse and fine task cross-entropy and gesture cross-entropy, at the input size."""
    task = torch.tensor([TASKS.index(im.task) for im in data.val])
    gesture = torch.tensor([im.gesture for im in data.val])
    total, n = 0.0, len(data.val)
    for s in range(0, n, 32):
        out = heads.ego(data.val_feats.keys[s:s + 32, 0].float().to(cfg.device),
                        task[s:s + 32].to(cfg.device))
        t, gi = task[s:s + 32].to(cfg.device), gesture[s:s + 32].to(cfg.device)
        loss = (task_ce(out["coarse_logits"].float(), t) + task_ce(out["fine_logits"].float(), t)
                + torch.nn.functional.cross_entropy(out["gesture_logits"].float(), gi,
                                                    ignore_index=-1))
        total += float(loss) * len(t)
    return total / n


def evaluate_heads(heads: GAAFDexHeads, data: TrainData, cfg: TrainConfig
                   ) -> dict[str, float]:
    """Fine-map KLD/SIM/NSS and gesture accuracy on the test split (logged, never used to
    choose a checkpoint)."""
    task = torch.tensor([TASKS.index(im.task) for im in data.test])
    fine, _, gesture, _ = heads_maps(heads, data.test_feats.keys[:, 0], task, cfg.device)
    gts = [read_gt(im) for im in data.test]
    scores = score_maps(list(fine), gts, crop_size=cfg.image_size)
    want = np.array([im.gesture for im in data.test])
    scores["gesture_acc"] = float(np.mean(gesture.argmax(1) == want))
    return scores


def train(cfg: TrainConfig, *, resume: bool = False, init: str | None = None
          ) -> dict[str, Any]:
    """Run (or resume) training; returns the last epoch's log entry. ``cfg`` is not changed:
    the run's own settings (the device of this process; with ``init``, that checkpoint's
    heads and input size) are a copy of it, which the checkpoints record."""
    check_device(cfg.device)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if cfg.device.startswith("cuda") else "gloo")
        if cfg.device.startswith("cuda"):
            cfg = replace(cfg, device=f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}")
    rank, world = rank_world()
    if world > 1 and cfg.corrections:
        raise InputError(cfg.corrections, "--corrections", "a single-process run (fine-tuning "
                         "on corrections is small; run it without torchrun)", f"{world} processes")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    init_ck = load_checkpoint(init, device=cfg.device) if init else None
    if init_ck is not None:  # the heads keep the checkpoint's shape and input size
        hc = init_ck.heads.config
        its = init_ck.meta.get("train_config", {})
        resize = int(its.get("resize", init_ck.image_size))
        cfg = replace(cfg, width=hc.width, norm=hc.norm, gesture_head=hc.gesture_head, mlp=hc.mlp,
                      key_block=init_ck.key_block, image_size=init_ck.image_size,
                      resize=max(resize, init_ck.image_size),
                      resize_aspect=its.get("resize_aspect", "squash"))  # before issue 36
    data, backbone = prepare(cfg)
    torch.manual_seed(cfg.seed)
    heads = GAAFDexHeads(HeadsConfig(dim=backbone.dim, width=cfg.width, norm=cfg.norm,
                                     gesture_head=cfg.gesture_head, mlp=cfg.mlp)
                          ).to(cfg.device)
    heads = heads.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    if init_ck is not None:
        heads.load_state_dict(init_ck.heads.state_dict())
    opt = make_optimizer(heads, cfg)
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
        start, best = int(ck.meta["epoch"]) + 1, float(ck.meta.get("best_val_loss", best))
    model = heads
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel

        model = DistributedDataParallel(heads)
    entry: dict[str, Any] = {}
    for epoch in range(start, cfg.epochs):
        set_epoch_lr(opt, cfg, epoch)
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
            cidx = (extra_batch(plan, "corr_order", step * world + rank, cfg.correction_batch)
                    if data.corr_keys is not None else None)
            nidx = (extra_batch(plan, "neg_order", step * world + rank, cfg.negative_batch)
                    if data.neg_keys is not None else None)
            losses = train_step(model, heads, data, plan, idx, cfg, epoch, cidx, neg_idx=nidx)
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
        val = validation_loss(heads, data, cfg)
        metrics = evaluate_heads(heads, data, cfg)
        train_time = time.perf_counter() - t0
        entry = {"epoch": epoch, "losses": {k: v / max(1, len(mine)) for k, v in sums.items()},
                 "val_loss": val, "test": metrics, "seconds": train_time,
                 "images_per_s": len(mine) * cfg.batch_size * (1 + cfg.num_exo) / step_time}
        if rank == 0:
            best = min(best, val)
            meta = {"epoch": epoch, "best_val_loss": best, "val_loss": val, "metrics": metrics,
                    "train_config": asdict(cfg)}
            stem = save_checkpoint(out / f"epoch_{epoch:03d}", heads, backbone=cfg.backbone,
                                   image_size=cfg.image_size, meta=meta, optimizer=opt,
                                   key_block=cfg.key_block)
            if val <= best:
                save_checkpoint(out / "best", heads, backbone=cfg.backbone,
                                image_size=cfg.image_size, meta=meta,
                                key_block=cfg.key_block)
            write_json(out / "last.json", {"last": stem.name})
            with open(out / "log.jsonl", "a") as f:
                f.write(json.dumps(entry) + "\n")
            if cfg.progress:
                print(f"epoch {epoch + 1}: loss {entry['losses'].get('total', 0):.3f}, "
                      f"val loss {val:.3f}, test KLD {metrics['KLD']:.3f} SIM {metrics['SIM']:.3f} "
                      f"NSS {metrics['NSS']:.3f} gesture {metrics['gesture_acc']:.2f}")
    if world > 1:
        dist.barrier()
    return entry
