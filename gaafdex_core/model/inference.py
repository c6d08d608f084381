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
        shared = heads.ego_shared(keys[s:s + batch].float().to(device))
        f, c, g, sc = shared_maps(heads, shared, t)
        fine.append(f)
        coarse.append(c)
        gesture.append(g)
        score.append(sc)
    return (torch.cat(fine).float().numpy(), torch.cat(coarse).float().numpy(),
            torch.cat(gesture).numpy(), torch.cat(score).numpy())


@torch.no_grad()
def shared_maps(heads: GAAFDexHeads, shared: dict[str, torch.Tensor], task: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`heads_maps` for one batch from the heads' task-free outputs
    (:meth:`~gaafdex_core.model.heads.GAAFDexHeads.ego_shared`), as CPU tensors."""
    t = task.to(shared["proj"].device)
    out = heads.ego_task(shared, t)
    return (normalised_map(out["fine_task_cam"]).cpu().float(),
            normalised_map(out["coarse_task_cam"]).cpu().float(),
            out["gesture_logits"].float().softmax(1).cpu(),
            task_scores(out, t).cpu())


#: How an image's task score can be read from the heads (what ranks an object's candidates
#: for a task; ``python benchmarks/auto_object.py`` measures each): ``probability`` (what
#: prediction uses: it chose the tool most often), the mean of the coarse and fine branches'
#: softmax probability of the task (how much more the image looks like one for this task than
#: for the others); ``logit``, the mean of the two branches' logits of the task (their CAMs'
#: averages: how much evidence for the task the image holds, whatever the other tasks');
#: ``peak``, the mean of the two task CAMs' maxima (the strongest local evidence, a small part
#: on a large crop).
SCORE_RULES = ("probability", "logit", "peak")


def task_scores(out: dict[str, torch.Tensor], task: torch.Tensor, rule: str = "probability"
                ) -> torch.Tensor:
    """N task scores by ``rule`` (:data:`SCORE_RULES`) from :meth:`GAAFDexHeads.ego_task`'s
    outputs for tasks ``task`` (N indices)."""
    idx = task.to(out["coarse_logits"].device).view(-1, 1)
    if rule == "probability":
        probs = out["coarse_logits"].float().softmax(1) + out["fine_logits"].float().softmax(1)
        return probs.gather(1, idx)[:, 0] / 2
    if rule == "logit":
        logits = out["coarse_logits"].float() + out["fine_logits"].float()
        return logits.gather(1, idx)[:, 0] / 2
    if rule == "peak":
        return (out["coarse_task_cam"].float().flatten(1).amax(1)
                + out["fine_task_cam"].float().flatten(1).amax(1)) / 2
    raise ValueError(f"score rule {rule!r}: expected one of {', '.join(SCORE_RULES)}")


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
def images_keys(backbone: ViT, rgbs: list[np.ndarray], *, image_size: int, device: str = "cpu",
                autocast: bool = True, batch: int = 8) -> torch.Tensor:
    """The backbone's keys (N×C×h×w, float32, on the CPU) of images resized to
    ``image_size``, ``batch`` at a time: what every task's heads read."""
    out = []
    for s in range(0, len(rgbs), batch):
        keys, _ = backbone_outputs(backbone, [view_image(r, image_size, 0)
                                              for r in rgbs[s:s + batch]],
                                   device, autocast=autocast)
        out.append(keys.cpu())
    return torch.cat(out) if out else torch.zeros((0, backbone.dim, 1, 1))


@torch.no_grad()
def keys_maps(heads: GAAFDexHeads, keys: torch.Tensor, task: str,
              shapes: list[tuple[int, int]], device: str = "cpu") -> list[dict[str, np.ndarray]]:
    """:func:`image_maps` from the images' keys (their sizes ``shapes``, H×W)."""
    check_task(task)
    fine, coarse, gesture, score = heads_maps(
        heads, keys, torch.full((len(keys),), TASKS.index(task)), device)
    return _image_size_maps(fine, coarse, gesture, score, shapes)


@torch.no_grad()
def task_maps(heads: GAAFDexHeads, shared: dict[str, torch.Tensor], task: str,
              shapes: list[tuple[int, int]]) -> list[dict[str, np.ndarray]]:
    """:func:`keys_maps` from the heads' task-free outputs of the images (every task of an
    image reads the same ones: they are computed once)."""
    check_task(task)
    n = len(shapes)
    f, c, g, s = shared_maps(heads, shared, torch.full((n,), TASKS.index(task)))
    return _image_size_maps(f.numpy(), c.numpy(), g.numpy(), s.numpy(), shapes)


def _image_size_maps(fine: np.ndarray, coarse: np.ndarray, gesture: np.ndarray,
                     score: np.ndarray, shapes: list[tuple[int, int]]
                     ) -> list[dict[str, np.ndarray]]:
    return [{"fine": np.clip(upsample(fine[i], hw), 0, 1),
             "coarse": np.clip(upsample(coarse[i], hw), 0, 1),
             "gesture_scores": gesture[i], "task_score": score[i]}
            for i, hw in enumerate(shapes)]


def images_maps(backbone: ViT, heads: GAAFDexHeads, rgbs: list[np.ndarray], task: str, *,
                image_size: int, device: str = "cpu", autocast: bool = True, batch: int = 8
                ) -> list[dict[str, np.ndarray]]:
    """:func:`image_maps` of several images (an object's candidates), batched."""
    check_task(task)
    keys = images_keys(backbone, rgbs, image_size=image_size, device=device,
                       autocast=autocast, batch=batch)
    return keys_maps(heads, keys, task, [r.shape[:2] for r in rgbs], device)
