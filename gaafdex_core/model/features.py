"""Backbone features of image lists, per augmented view, computed once and cached.

Because the backbone is frozen, training only ever needs its keys and saliency for each
image and view; they are stored as fp16 safetensors keyed by the backbone, input size,
views and the images' paths, sizes and modification times.
Views: 0 = the image resized to S×S; 1 = view 0 flipped left–right.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from gaafdex_core.io import atomic_write, read_color
from gaafdex_core.model.backbone import ViT, normalise

VIEWS = ("plain", "flip")


@dataclass
class FeatureSet:
    """``keys`` N×V×C×h×w and ``saliency`` N×V×h×w (mean CLS attention), fp16."""

    keys: torch.Tensor
    saliency: torch.Tensor


def view_image(rgb: np.ndarray, size: int, view: int) -> np.ndarray:
    """The S×S input of one view of an image."""
    out = cv2.resize(rgb, (size, size), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(out[:, ::-1]) if view == 1 else out


def view_points(points_px: np.ndarray, image_wh: tuple[int, int], size: int, view: int,
                patch: int) -> np.ndarray:
    """Pixel points of the original image → feature-grid coordinates (x, y) of a view."""
    w, h = image_wh
    x = (points_px[..., 0] + 0.5) * size / w
    y = (points_px[..., 1] + 0.5) * size / h
    if view == 1:
        x = size - x
    return np.stack([x / patch - 0.5, y / patch - 0.5], axis=-1)


@torch.no_grad()
def backbone_outputs(backbone: ViT, images: Sequence[np.ndarray], device: str,
                     *, autocast: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Keys (B×C×h×w) and saliency (B×h×w) of S×S RGB images."""
    x = normalise(torch.from_numpy(np.stack(images))).to(device)
    dev = "cuda" if device.startswith("cuda") else "cpu"
    with torch.autocast(dev, dtype=torch.bfloat16, enabled=autocast):
        out = backbone(x)
    return out["keys"].float(), out["cls_attention"].float().mean(dim=1)


def extract_features(backbone: ViT, paths: Sequence[Path], *, size: int, views: int,
                     device: str = "cpu", batch_size: int = 8, progress: bool = False,
                     desc: str = "features") -> FeatureSet:
    """Run the backbone over every image and view."""
    n = len(paths)
    grid = size // backbone.patch_size
    keys = torch.zeros((n, views, backbone.dim, grid, grid), dtype=torch.float16)
    sal = torch.zeros((n, views, grid, grid), dtype=torch.float16)
    jobs = [(i, v) for i in range(n) for v in range(views)]
    bar = None
    if progress:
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
        k, s = backbone_outputs(backbone, imgs, device)
        for j, (i, v) in enumerate(chunk):
            keys[i, v] = k[j].cpu().half()
            sal[i, v] = s[j].cpu().half()
        if bar is not None:
            bar.update(len(chunk))
    if bar is not None:
        bar.close()
    return FeatureSet(keys, sal)


def _cache_key(backbone_id: str, paths: Sequence[Path], size: int, views: int) -> str:
    h = hashlib.sha1(json.dumps([backbone_id, size, views]).encode())
    for p in paths:
        st = p.stat()
        h.update(f"{p.resolve()}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:20]


def cached_features(backbone: ViT, backbone_id: str, paths: Sequence[Path], *, size: int,
                    views: int, cache_root: Path, device: str = "cpu",
                    progress: bool = False, desc: str = "features") -> FeatureSet:
    """:func:`extract_features`, read from ``cache_root`` when already computed."""
    from safetensors.torch import load_file, save_file

    path = Path(cache_root) / f"{_cache_key(backbone_id, paths, size, views)}.safetensors"
    if path.exists():
        try:
            t = load_file(str(path))
            return FeatureSet(t["keys"], t["saliency"])
        except (OSError, RuntimeError, KeyError):
            path.unlink(missing_ok=True)
    feats = extract_features(backbone, paths, size=size, views=views, device=device,
                             progress=progress, desc=desc)
    tensors = {"keys": feats.keys.contiguous(), "saliency": feats.saliency.contiguous()}
    atomic_write(path, lambda tmp: save_file(tensors, str(tmp)))
    return feats
