"""What training reads: the dataset's labels, the cached backbone features of every view (and
of the corrections and negative crops it is given), the validation split, the fine ROI
weights of every exocentric view, and each epoch's plan.

Views are cached with the shorter side at the resize side (the paper's 512, at the nearest
multiple of the patch: 518 with the ViT-S/14) and the dataset's median aspect (LOCATE's
``Resize(512)``; ``--resize-aspect squash``: a square), and each step crops them in feature
space to the input side (448 → 32×32 cells): a random crop offset per image from the epoch
plan, as the paper's random 448 crop of the 512 image; view 1 is the flipped image. Without a
crop (``--resize`` = ``--image-size``) the views are squashed to the input square. The
validation images (every ``val_every``-th egocentric training image per task × tool) and the
test images are cached squashed to the input square, as inference sees them (and LOCATE's
test transform). The fine ROI weights are computed on the whole
cached view, in its pixels (:func:`~gaafdex_core.model.prototypes.roi_weights`), and
cropped with the features.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from gaafdex_core.data.corrections import CorrectionSet
from gaafdex_core.data.fah import FAHDataset, FAHImage, read_landmarks
from gaafdex_core.data.synth.negatives import negative_images
from gaafdex_core.errors import InputError
from gaafdex_core.funcfinger import FuncExtractConfig, func_extract
from gaafdex_core.io import image_size
from gaafdex_core.model.backbone import ViT, backbone_id, cache_dir, load_backbone
from gaafdex_core.model.config import TrainConfig
from gaafdex_core.model.features import (
    FeatureSet,
    cached_features,
    cached_size,
    crop_cells,
    crop_grid,
)
from gaafdex_core.model.prototypes import roi_weights
from gaafdex_core.taxonomy import TASKS


@dataclass
class TrainData:
    """The dataset's labels and cached features (``full`` = (w, h) cells of the training
    views, ``crop`` cells a side for what the heads see)."""

    exo: list[FAHImage]
    ego: list[FAHImage]
    val: list[FAHImage]
    test: list[FAHImage]
    exo_feats: FeatureSet
    ego_feats: FeatureSet
    val_feats: FeatureSet
    test_feats: FeatureSet
    exo_roi: torch.Tensor  # N_exo×V×h×w fine ROI weights on the full grid (0: no hand)
    exo_task: torch.Tensor
    ego_task: torch.Tensor
    ego_gesture: torch.Tensor
    full: tuple[int, int]  # (w, h) cells of a training view
    crop: int
    partners: list[np.ndarray] = field(default_factory=list)  # exo candidates per ego image
    corr_keys: torch.Tensor | None = None  # N×C×h×w corrections' features (view 0)
    corr_task: torch.Tensor | None = None
    corr_heat: torch.Tensor | None = None  # N×h×w corrected heatmaps on the feature grid
    corr_gesture: torch.Tensor | None = None
    neg_keys: torch.Tensor | None = None  # N×C×h×w negative crops' features (view 0)
    key_bias: torch.Tensor | None = None  # C: the key block's key-projection bias


def rank_world() -> tuple[int, int]:
    """The rank of this process and the number of processes (0, 1 without torchrun)."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def validation_split(ego: list[FAHImage], every: int) -> tuple[list[FAHImage], list[FAHImage]]:
    """(training, validation): every ``every``-th egocentric image of each task × tool, in
    file order, is held out for validation (the ``every``-th, the 2·``every``-th, …: with
    ``every`` 10, the 10th, the 20th, …; a pair with fewer images gives none)."""
    train: list[FAHImage] = []
    val: list[FAHImage] = []
    seen: dict[tuple[str, str], int] = {}
    for im in ego:
        k = seen.get((im.task, im.tool), 0)
        seen[(im.task, im.tool)] = k + 1
        (val if (k + 1) % every == 0 else train).append(im)
    return train, val


def exo_roi_weights(exo: list[FAHImage], cfg: TrainConfig, size: tuple[int, int],
                    cells: tuple[int, int], image_sizes: dict[Path, tuple[int, int]]
                    ) -> torch.Tensor:
    """Each exocentric view's fine ROI weights on its cached grid (N×V×h×w; ``size`` the
    view's (W, H) pixels, ``cells`` its (w, h) cells, ``image_sizes`` each image's (w, h))."""
    W, H = size
    out = torch.zeros((len(exo), cfg.views, cells[1], cells[0]), dtype=torch.float32)
    fx = FuncExtractConfig(rule=cfg.func_rule, tau=cfg.tau,  # type: ignore[arg-type]
                           tau_deg=cfg.tau_deg)
    for i, im in enumerate(exo):
        tip = func_extract(read_landmarks(im.landmarks_path), fx).tip  # None without a hand
        if tip is None:
            continue
        w, h = image_sizes[im.path]
        x, y = (tip[0] + 0.5) * W / w - 0.5, (tip[1] + 0.5) * H / h - 0.5
        for v in range(cfg.views):
            vx = W - 1 - x if v == 1 else x
            out[i, v] = torch.from_numpy(roi_weights((vx, y), cfg.roi_radius_px,
                                                     (cells[1], cells[0]), (W, H)))
    return out


def prepare(cfg: TrainConfig, backbone: ViT | None = None) -> tuple[TrainData, ViT]:
    """Scan the dataset and compute (or read) the backbone features of every view."""
    ds = FAHDataset.load(cfg.data)
    negatives = negative_images(cfg.negatives) if cfg.negatives else None  # checked first
    backbone = backbone or load_backbone(cfg.backbone, cfg.backbone_weights,
                                         key_block=cfg.key_block).to(cfg.device)
    features_id = backbone_id(cfg.backbone, cfg.backbone_weights, backbone)
    root = Path(cfg.cache) if cfg.cache else cache_dir() / "features"
    rank, world = rank_world()
    patch = backbone.patch_size
    sizes = {im.path: image_size(im.path) for im in ds.exo + ds.ego}  # headers, read once
    if cfg.resize == cfg.image_size:  # no crop: the input square
        size = (cfg.image_size, cfg.image_size)
    else:
        aspect = (median_aspect(sizes.values())
                  if cfg.resize_aspect == "keep" else None)
        size = cached_size(cfg.resize, patch, aspect)
    full, crop = (size[0] // patch, size[1] // patch), crop_cells(cfg.image_size, patch)

    def feats(images: list[FAHImage] | list[Path], size: int | tuple[int, int], views: int,
              desc: str) -> FeatureSet:
        paths = [im if isinstance(im, Path) else im.path for im in images]
        if world > 1 and rank != 0:
            dist.barrier()  # process 0 computes first
        f = cached_features(backbone, features_id, paths, size=size,
                            views=views, cache_root=root, device=cfg.device,
                            progress=cfg.progress and rank == 0, desc=desc)
        if world > 1 and rank == 0:
            dist.barrier()
        return f

    ego, val = validation_split(ds.ego, cfg.val_every)
    if not val:
        raise InputError(ds.root, "egocentric", f"at least {cfg.val_every} egocentric training "
                         f"images of one task × tool (every {cfg.val_every}th is held out for "
                         "validation; --val-every)", f"{len(ds.ego)} images")
    data = TrainData(
        ds.exo, ego, val, ds.test,
        feats(ds.exo, size, cfg.views, "exocentric features"),
        feats(ego, size, cfg.views, "egocentric features"),
        feats(val, cfg.image_size, 1, "validation features"),
        feats(ds.test, cfg.image_size, 1, "test features"),
        exo_roi_weights(ds.exo, cfg, size, full, sizes),
        torch.tensor([TASKS.index(im.task) for im in ds.exo]),
        torch.tensor([TASKS.index(im.task) for im in ego]),
        torch.tensor([im.gesture for im in ego]),
        full, crop,
    )
    by_pair: dict[tuple[str, str], list[int]] = {}
    by_task: dict[str, list[int]] = {}
    for i, im in enumerate(ds.exo):
        by_pair.setdefault((im.task, im.tool), []).append(i)
        by_task.setdefault(im.task, []).append(i)
    for im in ego:
        cand = by_pair.get((im.task, im.tool)) or by_task.get(im.task)
        if not cand:
            raise InputError(ds.root, f"exocentric/{im.task}",
                             "exocentric images for every egocentric task", "none")
        data.partners.append(np.asarray(cand))
    if cfg.corrections:
        _add_corrections(data, cfg, lambda ims, d: feats(ims, cfg.image_size, 1, d), crop)
    if negatives:
        data.neg_keys = feats(negatives, cfg.image_size, 1, "negative features").keys[:, 0]
    data.key_bias = backbone.key_bias().detach().float().cpu()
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
    data.corr_keys = feats(images, "correction features").keys[:, 0]
    data.corr_task = torch.tensor([TASKS.index(s.task) for s in train_part.samples])
    data.corr_heat = torch.from_numpy(np.stack([
        cv2.resize(train_part.heatmap(i), (grid, grid), interpolation=cv2.INTER_AREA)
        for i in range(len(train_part))])).float()
    data.corr_gesture = torch.tensor([s.gesture_id for s in train_part.samples])


def epoch_plan(data: TrainData, cfg: TrainConfig, epoch: int) -> dict[str, torch.Tensor]:
    """The epoch's order, views, crop offsets and exocentric picks, the same on every
    process."""
    g = torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)
    n = len(data.ego)
    order = torch.randperm(n, generator=g)
    ego_view = torch.randint(cfg.views, (n,), generator=g)
    exo_view = torch.randint(cfg.views, (n, cfg.num_exo), generator=g)
    pick = torch.rand((n, cfg.num_exo), generator=g)
    exo_idx = torch.stack([torch.from_numpy(data.partners[i][
        (pick[i] * len(data.partners[i])).long().clamp_max(len(data.partners[i]) - 1).numpy()])
        for i in range(n)])
    room = (data.full[0] - data.crop + 1, data.full[1] - data.crop + 1)
    plan = {"order": order, "ego_view": ego_view, "exo_view": exo_view, "exo_idx": exo_idx,
            "kmeans_seed": torch.randint(2**31 - 1, (1,), generator=g),
            "ego_crop": crop_offsets(room, (n,), g),
            "exo_crop": crop_offsets(room, (n, cfg.num_exo), g)}
    if data.corr_keys is not None:
        plan["corr_order"] = torch.randperm(len(data.corr_keys), generator=g)
    if data.neg_keys is not None:
        plan["neg_order"] = torch.randperm(len(data.neg_keys), generator=g)
    return plan


def crop_offsets(room: tuple[int, int], shape: tuple[int, ...], g: torch.Generator
                 ) -> torch.Tensor:
    """Random (x, y) cell offsets, shape × 2, x < room[0] and y < room[1] (a square room
    draws both at once, as before views could be oblong)."""
    if room[0] == room[1]:
        return torch.randint(room[0], (*shape, 2), generator=g)
    return torch.stack([torch.randint(room[0], shape, generator=g),
                        torch.randint(room[1], shape, generator=g)], dim=-1)


def median_aspect(sizes: Iterable[tuple[int, int]]) -> float:
    """The median W / H of images of these (w, h) sizes."""
    return float(np.median([w / h for w, h in sizes]))


def extra_batch(plan: dict, key: str, step: int, size: int) -> torch.Tensor:
    """The step's indices into an extra set (``corr_order``: the corrections, ``neg_order``:
    the negatives): consecutive slices of the epoch's order, wrapping."""
    order = plan[key]
    return order[(torch.arange(size) + step * size) % len(order)]


def batch_features(data: TrainData, plan: dict, idx: torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """A batch's cropped backbone outputs in the epoch's views: egocentric keys and CLS
    attention (B×C×c×c, B×heads×c×c), its exocentric partners' keys ((B·E)×C×c×c) and their
    fine ROI weights ((B·E)×c×c)."""
    ev = plan["ego_view"][idx]
    xi, xv = plan["exo_idx"][idx].reshape(-1), plan["exo_view"][idx].reshape(-1)
    eo, xo = plan["ego_crop"][idx], plan["exo_crop"][idx].reshape(-1, 2)
    c = data.crop
    return (crop_grid(data.ego_feats.keys[idx, ev], eo, c).float(),
            crop_grid(data.ego_feats.attention[idx, ev], eo, c).float(),
            crop_grid(data.exo_feats.keys[xi, xv], xo, c).float(),
            crop_grid(data.exo_roi[xi, xv], xo, c))
