"""Backbone features of image lists, per augmented view, computed once and cached.

Because the backbone is frozen, training only ever needs its keys and CLS attention (per
head) for each image and view; they are stored as fp16 safetensors keyed by the backbone,
input size, views and the images' paths, sizes and modification times. An extraction is
saved in blocks as it goes, so one that is stopped (a session's end) resumes where it was.
Views: 0 = the image resized to S×S (or W×H); 1 = view 0 flipped left–right.

The paper's training images are resized to 512 and randomly cropped to 448; with a frozen
backbone that is done in feature space: the views are cached with the shorter side S ≈ 512
(the nearest multiple of the patch) and the aspect kept (:func:`cached_size`; LOCATE's
``Resize(512)``) or squashed to S×S, and each step takes a random crop of the grid
(:func:`crop_cells` cells, 448 px worth) from them (:func:`crop_grid`).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from gaafdex_core.io import atomic_write, read_color
from gaafdex_core.model.backbone import ViT, normalise

VIEWS = ("plain", "flip")
BLOCK_IMAGES = 64  # images per saved block of an extraction (its resume granularity)


@dataclass
class FeatureSet:
    """``keys`` N×V×C×h×w and ``attention`` N×V×heads×h×w (the last block's CLS attention),
    fp16."""

    keys: torch.Tensor
    attention: torch.Tensor

    @property
    def saliency(self) -> torch.Tensor:
        """N×V×h×w: the CLS attention's mean over heads (DINO's saliency map)."""
        return self.attention.float().mean(dim=2)


def cached_side(resize: int, patch: int) -> int:
    """The side at which a view is cached for a resize of ``resize`` px: the nearest multiple
    of the patch (512 → 518 at patch 14, 512 at patch 16)."""
    return max(1, round(resize / patch)) * patch


def cached_size(resize: int, patch: int, aspect: float | None) -> tuple[int, int]:
    """(W, H) at which a view is cached: the shorter side :func:`cached_side`, the longer the
    nearest multiple of the patch to it × ``aspect`` (W / H; None or 1: a square)."""
    s = cached_side(resize, patch)
    if aspect is None or aspect == 1:
        return s, s
    long = max(1, round(resize * max(aspect, 1 / aspect) / patch)) * patch
    return (long, s) if aspect > 1 else (s, long)


def crop_cells(image_size: int, patch: int) -> int:
    """Grid cells of a crop of ``image_size`` px (448 → 32 at patch 14, 28 at patch 16)."""
    return image_size // patch


def crop_grid(x: torch.Tensor, offsets: torch.Tensor, cells: int) -> torch.Tensor:
    """Crop each map of ``x`` (B×…×h×w) to cells×cells at its (x, y) cell offset (B×2)."""
    return torch.stack([x[b, ..., int(oy):int(oy) + cells, int(ox):int(ox) + cells]
                        for b, (ox, oy) in enumerate(offsets.tolist())])


def width_height(size: int | tuple[int, int]) -> tuple[int, int]:
    """(W, H) of a view size given as S (a square) or (W, H)."""
    return (size, size) if isinstance(size, int) else (size[0], size[1])


def view_image(rgb: np.ndarray, size: int | tuple[int, int], view: int) -> np.ndarray:
    """The S×S (or W×H, ``size`` = (W, H)) input of one view of an image."""
    w, h = width_height(size)
    out = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(out[:, ::-1]) if view == 1 else out


@torch.no_grad()
def backbone_outputs(backbone: ViT, images: Sequence[np.ndarray], device: str,
                     *, autocast: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Keys (B×C×h×w) and CLS attention per head (B×heads×h×w) of S×S RGB images."""
    x = normalise(torch.from_numpy(np.stack(images))).to(device)
    dev = "cuda" if device.startswith("cuda") else "cpu"
    with torch.autocast(dev, dtype=torch.bfloat16, enabled=autocast):
        out = backbone(x)
    return out["keys"].float(), out["cls_attention"].float()


def extract_features(backbone: ViT, paths: Sequence[Path], *, size: int | tuple[int, int],
                     views: int, device: str = "cpu", batch_size: int = 8,
                     progress: bool = False, desc: str = "features", bar: Any = None
                     ) -> FeatureSet:
    """Run the backbone over every image and view (``size``: S, or (W, H); ``bar``: a tqdm
    bar to advance instead of opening one)."""
    n = len(paths)
    w, h = width_height(size)
    gw, gh = w // backbone.patch_size, h // backbone.patch_size
    keys = torch.zeros((n, views, backbone.dim, gh, gw), dtype=torch.float16)
    att = torch.zeros((n, views, backbone.heads, gh, gw), dtype=torch.float16)
    jobs = [(i, v) for i in range(n) for v in range(views)]
    own_bar = bar is None and progress
    if own_bar:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), unit="view", desc=desc)
    cache: dict[int, np.ndarray] = {}
    for start in range(0, len(jobs), batch_size):
        chunk = jobs[start:start + batch_size]
        imgs = []
        for i, v in chunk:
            if i not in cache:
                cache = {i: read_color(paths[i])}
            imgs.append(view_image(cache[i], size, v))
        k, a = backbone_outputs(backbone, imgs, device)
        for j, (i, v) in enumerate(chunk):
            keys[i, v] = k[j].cpu().half()
            att[i, v] = a[j].cpu().half()
        if bar is not None:
            bar.update(len(chunk))
    if own_bar:
        bar.close()
    return FeatureSet(keys, att)


def _cache_key(backbone_id: str, paths: Sequence[Path], size: int | tuple[int, int],
               views: int) -> str:
    w, ht = width_height(size)
    key_size = w if w == ht else [w, ht]  # a square is keyed as before
    h = hashlib.sha1(json.dumps([backbone_id, key_size, views, "attention-per-head"]).encode())
    for p in paths:
        st = p.stat()
        h.update(f"{p.resolve()}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:20]


def cached_features(backbone: ViT, backbone_id: str, paths: Sequence[Path], *,
                    size: int | tuple[int, int], views: int, cache_root: Path,
                    device: str = "cpu", progress: bool = False, desc: str = "features",
                    block: int = BLOCK_IMAGES) -> FeatureSet:
    """:func:`extract_features`, read from ``cache_root`` when already computed.

    It is computed in blocks of ``block`` images, each saved as it is done (in
    ``<key>.blocks/``), so an extraction that is stopped resumes at its last whole block; the
    blocks are joined into ``<key>.safetensors`` at the end and removed."""
    key = _cache_key(backbone_id, paths, size, views)
    path = Path(cache_root) / f"{key}.safetensors"
    whole = _read_block(path, len(paths), views)
    if whole is not None:
        return whole
    path.unlink(missing_ok=True)  # unreadable: computed again
    blocks_dir = Path(cache_root) / f"{key}.blocks"
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(paths) * views, unit="view", desc=desc)
    parts: list[FeatureSet] = []
    for start in range(0, len(paths), block):
        chunk = paths[start:start + block]
        part_path = blocks_dir / f"{start:07d}_{len(chunk)}.safetensors"
        part = _read_block(part_path, len(chunk), views)
        if part is None:
            part = extract_features(backbone, chunk, size=size, views=views, device=device,
                                    bar=bar)
            blocks_dir.mkdir(parents=True, exist_ok=True)
            _write(part_path, part)
        elif bar is not None:
            bar.update(len(chunk) * views)
        parts.append(part)
    if bar is not None:
        bar.close()
    feats = parts[0] if len(parts) == 1 else FeatureSet(
        torch.cat([p.keys for p in parts]), torch.cat([p.attention for p in parts]))
    del parts
    _write(path, feats)
    shutil.rmtree(blocks_dir, ignore_errors=True)  # another process may be removing it too
    return feats


def _read_block(path: Path, n: int, views: int) -> FeatureSet | None:
    """Saved features, or None when missing, unreadable or not n images × views."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    if not path.exists():
        return None
    try:
        t = load_file(str(path))
        feats = FeatureSet(t["keys"], t["attention"])
    except (OSError, RuntimeError, KeyError, SafetensorError):
        return None
    return feats if feats.keys.shape[:2] == (n, views) else None


def _write(path: Path, feats: FeatureSet) -> None:
    from safetensors.torch import save_file

    tensors = {"keys": feats.keys.contiguous(), "attention": feats.attention.contiguous()}
    atomic_write(path, lambda tmp: save_file(tensors, str(tmp)))
