"""Model inference: the heads over backbone keys → fine and coarse maps and gesture
probabilities, and those maps at an image's own size. Prediction, evaluation and training's
per-epoch scoring all call these.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from gaafdex_core.model.backbone import ViT
from gaafdex_core.model.features import backbone_outputs, view_image
from gaafdex_core.model.heads import GAAFDexHeads, normalised_map
from gaafdex_core.taxonomy import TASKS, check_task


@torch.no_grad()
def heads_maps(heads: GAAFDexHeads, keys: torch.Tensor, task: torch.Tensor, device: str,
               batch: int = 32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fine maps, coarse maps (N×h×w, [0, 1], on the feature grid) and gesture
    probabilities (N×14) of backbone keys (N×C×h×w) for tasks (N task indices)."""
    fine, coarse, gesture = [], [], []
    for s in range(0, len(keys), batch):
        out = heads.ego(keys[s:s + batch].float().to(device), task[s:s + batch].to(device))
        fine.append(normalised_map(out["fine_task_cam"]).cpu())
        coarse.append(normalised_map(out["coarse_task_cam"]).cpu())
        gesture.append(out["gesture_logits"].float().softmax(1).cpu())
    return (torch.cat(fine).float().numpy(), torch.cat(coarse).float().numpy(),
            torch.cat(gesture).numpy())


def upsample(maps: np.ndarray, shape_hw: tuple[int, int]) -> np.ndarray:
    """h×w map(s) (or N×h×w) → H×W, bilinear."""
    t = torch.from_numpy(np.asarray(maps, np.float32))
    squeeze = t.ndim == 2
    t = t[None, None] if squeeze else t[:, None]
    up = F.interpolate(t, size=shape_hw, mode="bilinear", align_corners=False)[:, 0].numpy()
    return up[0] if squeeze else up


@torch.no_grad()
def image_maps(backbone: ViT, heads: GAAFDexHeads, rgb: np.ndarray, task: str, *,
               image_size: int, device: str = "cpu", autocast: bool = True
               ) -> dict[str, np.ndarray]:
    """One image's fine and coarse heatmaps (H×W in [0, 1], the image's own size) and its
    gesture probabilities (14) for ``task``."""
    check_task(task)
    keys, _ = backbone_outputs(backbone, [view_image(rgb, image_size, 0)], device,
                               autocast=autocast)
    fine, coarse, gesture = heads_maps(heads, keys, torch.tensor([TASKS.index(task)]), device)
    h, w = rgb.shape[:2]
    return {"fine": np.clip(upsample(fine[0], (h, w)), 0, 1),
            "coarse": np.clip(upsample(coarse[0], (h, w)), 0, 1),
            "gesture_scores": gesture[0]}
