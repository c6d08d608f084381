"""The GAAF-Dex losses: task cross-entropy, prototype cosine margin, concentration, gesture."""

from __future__ import annotations

import torch
import torch.nn.functional as F

ALPHA = 0.5  # cosine margin of the prototype loss
LAMBDA_CONCENTRATION = 0.07


def prototype_loss(embedding: torch.Tensor, prototype: torch.Tensor, alpha: float = ALPHA
                   ) -> torch.Tensor:
    """max(0, 1 − cos(embedding, prototype) − α), averaged: B×C, B×C → scalar."""
    cos = F.cosine_similarity(embedding, prototype, dim=1)
    return (1.0 - cos - alpha).clamp_min(0).mean()


def concentration_loss(cam: torch.Tensor) -> torch.Tensor:
    """Ours (``--concentration task``): the spatial spread of the task's map around its
    centroid (B×h×w → scalar), in grid cells² divided by the grid area."""
    _, h, w = cam.shape
    flat = cam.flatten(1)
    flat = flat - flat.min(dim=1, keepdim=True).values
    p = flat / (flat.sum(dim=1, keepdim=True) + 1e-12)
    yy, xx = torch.meshgrid(torch.arange(h, dtype=cam.dtype, device=cam.device),
                            torch.arange(w, dtype=cam.dtype, device=cam.device), indexing="ij")
    xx, yy = xx.reshape(1, -1), yy.reshape(1, -1)
    cx, cy = (p * xx).sum(1, keepdim=True), (p * yy).sum(1, keepdim=True)
    var = (p * ((xx - cx) ** 2 + (yy - cy) ** 2)).sum(1)
    return (var / (h * w)).mean()


def class_concentration_loss(cams: torch.Tensor) -> torch.Tensor:
    """The paper's concentration loss (after LOCATE/SCOPS), B×T×h×w → scalar: each class's
    map min–max normalised, + 10⁻³, divided by its sum (a spatial pdf); its variance about
    its centre in coordinates spanning [−1, 1); **summed over the T classes** (the paper's
    text; LOCATE's code averages them), averaged over the batch."""
    h, w = cams.shape[2:]
    flat = cams.flatten(2)
    lo = flat.min(dim=2, keepdim=True).values
    hi = flat.max(dim=2, keepdim=True).values
    p = (flat - lo) / (hi - lo + 1e-10) + 1e-3
    p = p / p.sum(dim=2, keepdim=True)
    yy, xx = torch.meshgrid(torch.arange(h, dtype=cams.dtype, device=cams.device) / h * 2 - 1,
                            torch.arange(w, dtype=cams.dtype, device=cams.device) / w * 2 - 1,
                            indexing="ij")
    xx, yy = xx.reshape(1, 1, -1), yy.reshape(1, 1, -1)
    cx, cy = (p * xx).sum(2, keepdim=True), (p * yy).sum(2, keepdim=True)
    var = (p * ((xx - cx) ** 2 + (yy - cy) ** 2)).sum(2)  # B×T
    return var.sum(1).mean()


def task_ce(logits: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of B×T task logits."""
    return F.cross_entropy(logits, task)


def outlier_exposure_loss(logits: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of B×T task logits to the uniform distribution over the tasks (Hendrycks
    et al., ICLR 2019's outlier exposure): zero gradient once an image favours no task."""
    return -F.log_softmax(logits, dim=1).mean(dim=1).mean()


def heatmap_kld_loss(cam: torch.Tensor, target: torch.Tensor, eps: float = 1e-12
                     ) -> torch.Tensor:
    """The evaluation's own KLD (DESIGN.md §4) as a loss: each B×h×w map min–max normalised
    and divided by its sum (P), each target divided by its sum (Q); Σ Q·log(Q/(P+ε)+ε),
    averaged over the batch. Used on the fine branch with operators' corrected heatmaps."""
    flat = cam.flatten(1)
    lo = flat.min(dim=1, keepdim=True).values
    hi = flat.max(dim=1, keepdim=True).values
    p = (flat - lo) / (hi - lo + 1e-6)
    p = p / (p.sum(dim=1, keepdim=True) + eps)
    q = target.flatten(1).clamp_min(0)
    q = q / (q.sum(dim=1, keepdim=True) + eps)
    return (q * torch.log(q / (p + eps) + eps)).sum(1).mean()
