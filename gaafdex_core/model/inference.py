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
               batch: int = 32) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fine maps, coarse maps (N×h×w, [0, 1], on the feature grid), gesture probabilities
    (N×14) and task scores (N: the mean of the coarse and fine branches' softmax probability
    of the task, how much the image looks like one for it) of backbone keys (N×C×h×w) for
    tasks (N task indices)."""
    fine, coarse, gesture, score = [], [], [], []
    for s in range(0, len(keys), batch):
        t = task[s:s + batch].to(device)
        out = heads.ego(keys[s:s + batch].float().to(device), t)
        fine.append(normalised_map(out["fine_task_cam"]).cpu())
        coarse.append(normalised_map(out["coarse_task_cam"]).cpu())
        gesture.append(out["gesture_logits"].float().softmax(1).cpu())
        probs = (out["coarse_logits"].float().softmax(1) + out["fine_logits"].float().softmax(1))
        score.append((probs.gather(1, t.view(-1, 1))[:, 0] / 2).cpu())
    return (torch.cat(fine).float().numpy(), torch.cat(coarse).float().numpy(),
            torch.cat(gesture).numpy(), torch.cat(score).numpy())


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
    """One image's fine and coarse heatmaps (H×W in [0, 1], the image's own size), its
    gesture probabilities (14) and its task score (:func:`heads_maps`) for ``task``."""
    return images_maps(backbone, heads, [rgb], task, image_size=image_size, device=device,
                       autocast=autocast)[0]


@torch.no_grad()
def images_maps(backbone: ViT, heads: GAAFDexHeads, rgbs: list[np.ndarray], task: str, *,
                image_size: int, device: str = "cpu", autocast: bool = True, batch: int = 8
                ) -> list[dict[str, np.ndarray]]:
    """:func:`image_maps` of several images (an object's candidates), batched."""
    check_task(task)
    out: list[dict[str, np.ndarray]] = []
    for s in range(0, len(rgbs), batch):
        chunk = rgbs[s:s + batch]
        keys, _ = backbone_outputs(backbone, [view_image(r, image_size, 0) for r in chunk],
                                   device, autocast=autocast)
        fine, coarse, gesture, score = heads_maps(
            heads, keys, torch.full((len(chunk),), TASKS.index(task)), device)
        for i, rgb in enumerate(chunk):
            h, w = rgb.shape[:2]
            out.append({"fine": np.clip(upsample(fine[i], (h, w)), 0, 1),
                        "coarse": np.clip(upsample(coarse[i], (h, w)), 0, 1),
                        "gesture_scores": gesture[i], "task_score": score[i]})
    return out
