"""The two prototypes the egocentric embeddings are pulled toward: PartSelect's coarse one
(an object part of the exocentric images) and the fine one (the features around the
functional fingertip).

Notation: E exocentric images of a sample, C channels, h×w the feature grid.

PartSelect, ``mode="locate"`` (the paper's, after LOCATE; the default): on each exocentric
image the task CAM is min–max normalised and the features above ``cam_threshold`` (0.6)
are kept; they are clustered by k-means (K = 3, Euclidean, from k random points, up to 300
Lloyd iterations: LOCATE's ``fast_pytorch_kmeans`` settings); each centroid's cosine map on
the egocentric features is min–max normalised and binarised at its mean, the egocentric
DINO saliency is binarised at its mean, and each centroid scores
(|S ∩ D| / |S| + |D| / |S ∪ D|) / 2 (LOCATE's published score, S the centroid's binary map,
D the saliency's). The best centroid is the prototype unless its score is below
``min_score`` (0.6): then the sample has no coarse prototype (and no coarse prototype loss).

``mode="soft"`` (ours before issue 11, kept as a named option): the top 30 % of the
exocentric CAM over all images, cosine k-means, and the centroid whose clipped similarity
map has the most saliency-weighted mass; never rejects. ``mode="cam"`` (the ablation "w/o
PartSelect"): no clustering, the exocentric features averaged under their min–max
normalised task CAMs.

The fine prototype is the mean of the exocentric features *upsampled to the input size*
inside a disc of ``radius_px`` around the fingertip: computed exactly, without upsampling,
as a weighted sum over the grid (:func:`roi_weights`, the adjoint of bilinear upsampling).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F

PartSelectMode = Literal["locate", "soft", "cam"]
CAM_THRESHOLD = 0.6  # LOCATE's aff_cam_thd
MIN_PART_SCORE = 0.6  # LOCATE's part_iou_thd


def kmeans(x: torch.Tensor, k: int, *, iters: int = 20, cosine: bool = True,
           init: str = "k-means++", generator: torch.Generator | None = None
           ) -> tuple[torch.Tensor, torch.Tensor]:
    """K-means in torch: x N×C → (centroids k×C, labels N). ``cosine``: on unit-normalised
    features (centroids unit too); else Euclidean on the raw features. Seeding from
    ``generator``: ``k-means++``, or ``random`` (k distinct points, LOCATE's); then at most
    ``iters`` Lloyd iterations, fewer once no point changes cluster; fewer points than k
    gives fewer centroids."""
    if cosine:
        x = F.normalize(x, dim=1)
    n = x.shape[0]
    k = min(k, n)

    def dist(c: torch.Tensor) -> torch.Tensor:
        return (1 - x @ c).clamp_min(0) if cosine else ((x - c) ** 2).sum(1)

    if init == "random":
        c = x[torch.randperm(n, generator=generator)[:k].to(x.device)]
    else:
        first = torch.randint(n, (1,), generator=generator, device=x.device)
        centroids = [x[first[0]]]
        for _ in range(1, k):
            d = torch.stack([dist(c) for c in centroids]).min(dim=0).values
            probs = d / d.sum() if d.sum() > 0 else torch.full_like(d, 1.0 / n)
            centroids.append(x[torch.multinomial(probs, 1, generator=generator)[0]])
        c = torch.stack(centroids)
    sq = (x * x).sum(1, keepdim=True)
    labels = torch.full((n,), -1, dtype=torch.long, device=x.device)
    for _ in range(iters):  # Lloyd's, until no point changes cluster
        if cosine:
            new_labels = (x @ c.T).argmax(dim=1)
        else:  # ‖x − c‖² = ‖x‖² − 2 x·c + ‖c‖², one matrix product
            new_labels = (sq - 2 * x @ c.T + (c * c).sum(1)).argmin(dim=1)
        if torch.equal(new_labels, labels):
            break
        labels = new_labels
        onehot = F.one_hot(labels, k).to(x.dtype)
        counts = onehot.sum(0)[:, None]
        c = torch.where(counts > 0, onehot.T @ x / counts.clamp_min(1), c)
        if cosine:
            c = F.normalize(c, dim=1)
    return c, labels


def _minmax(x: torch.Tensor) -> torch.Tensor:
    return (x - x.min()) / (x.max() - x.min() + 1e-12)


def locate_saliency(attention: torch.Tensor, backbone: str) -> torch.Tensor:
    """LOCATE's egocentric saliency (B×heads×h×w CLS attention → B×h×w): each head's map
    binarised at its mean, the heads averaged (DINO ViT-S/16: heads 0, 1, 3, as LOCATE;
    other backbones: all), min–max normalised."""
    heads = [0, 1, 3] if backbone == "dino_vits16" else list(range(attention.shape[1]))
    a = attention[:, heads].flatten(2)
    sal = (a > a.mean(dim=2, keepdim=True)).float().mean(1)
    lo, hi = sal.min(1, keepdim=True).values, sal.max(1, keepdim=True).values
    return ((sal - lo) / (hi - lo + 1e-15)).view(attention.shape[0], *attention.shape[2:])


def part_select(exo_feats: torch.Tensor, exo_cam_task: torch.Tensor, ego_feats: torch.Tensor,
                ego_saliency: torch.Tensor, *, k: int = 3, mode: PartSelectMode = "locate",
                kmeans_iters: int = 300, kmeans_init: str = "random",
                generator: torch.Generator | None = None) -> torch.Tensor | None:
    """PartSelect for one sample (module docstring): ``exo_feats`` E×C×h×w and
    ``exo_cam_task`` E×h×w (the task's CAM) of its exocentric images, ``ego_feats`` C×h×w and
    ``ego_saliency`` h×w of its egocentric image → the coarse prototype (C), or None. The
    k-means (``locate`` and ``soft``) runs ``kmeans_iters`` at most from ``kmeans_init``."""
    C = exo_feats.shape[1]
    ego = F.normalize(ego_feats.reshape(C, -1).T.detach().float(), dim=1)  # hw×C
    if mode == "cam":
        w = torch.stack([_minmax(c) for c in exo_cam_task.float()])
        return (torch.einsum("echw,ehw->c", exo_feats.float(), w) / (w.sum() + 1e-12)).detach()
    if mode == "soft":
        feats = exo_feats.permute(0, 2, 3, 1).reshape(-1, C)
        act = exo_cam_task.reshape(-1)
        top = act.topk(min(max(k, int(0.3 * act.numel())), act.numel())).indices
        centroids, _ = kmeans(feats[top].detach().float(), k, iters=kmeans_iters,
                              init=kmeans_init, generator=generator)
        sal = _minmax(ego_saliency.reshape(-1).float())
        scores = []
        for c in centroids:
            s = (ego @ c).clamp_min(0)
            s = s / (s.max() + 1e-12)
            scores.append((s * sal).sum() / (s.sum() + 1e-12))
        return centroids[int(torch.stack(scores).argmax())]
    kept = [exo_feats[e].reshape(C, -1).T[_minmax(exo_cam_task[e].reshape(-1)) > CAM_THRESHOLD]
            for e in range(exo_feats.shape[0])]
    feats = torch.cat(kept).detach().float()
    if feats.shape[0] < k:
        return None
    centroids, _ = kmeans(feats, k, cosine=False, iters=kmeans_iters, init=kmeans_init,
                          generator=generator)
    centroids = F.normalize(centroids, dim=1)
    sal = ego_saliency.reshape(-1).float()
    sal_hard = sal > sal.mean()
    best, best_score = None, -1.0
    for c in centroids:
        s = _minmax(ego @ c)
        s_hard = s > s.mean()
        inter = float((s_hard & sal_hard).sum())
        union = float((s_hard | sal_hard).sum())
        score = (inter / max(1.0, float(s_hard.sum()))
                 + float(sal_hard.sum()) / max(1.0, union)) / 2
        if score > best_score:
            best, best_score = c, score
    return best if best_score >= MIN_PART_SCORE else None


def roi_weights(tip_px: tuple[float, float], radius_px: float, grid_hw: tuple[int, int],
                size_px: tuple[int, int]) -> np.ndarray:
    """h×w weights (summing to 1, or all zero when the disc misses the image) such that
    Σ weights · features = the mean, over the pixels of the disc of ``radius_px`` around
    ``tip_px`` (x, y in pixels of an image of ``size_px`` = (W, H)), of the features
    bilinearly upsampled to that size (``align_corners=False``, as :func:`upsample`)."""
    h, w = grid_hw
    W, H = size_px
    x0 = max(0, int(np.floor(tip_px[0] - radius_px)))
    x1 = min(W - 1, int(np.ceil(tip_px[0] + radius_px)))
    y0 = max(0, int(np.floor(tip_px[1] - radius_px)))
    y1 = min(H - 1, int(np.ceil(tip_px[1] + radius_px)))
    out = np.zeros((h, w), np.float64)
    if x0 > x1 or y0 > y1:
        return out
    yy, xx = np.mgrid[y0:y1 + 1, x0:x1 + 1]
    inside = (xx - tip_px[0]) ** 2 + (yy - tip_px[1]) ** 2 <= radius_px ** 2
    xx, yy = xx[inside], yy[inside]
    if xx.size == 0:
        return out
    gx = np.clip((xx + 0.5) * w / W - 0.5, 0, w - 1)
    gy = np.clip((yy + 0.5) * h / H - 0.5, 0, h - 1)
    ix, iy = np.floor(gx).astype(int), np.floor(gy).astype(int)
    fx, fy = gx - ix, gy - iy
    jx, jy = np.minimum(ix + 1, w - 1), np.minimum(iy + 1, h - 1)
    for cy, cx, wt in ((iy, ix, (1 - fx) * (1 - fy)), (iy, jx, fx * (1 - fy)),
                       (jy, ix, (1 - fx) * fy), (jy, jx, fx * fy)):
        np.add.at(out, (cy, cx), wt)
    return out / xx.size


def fine_prototype(exo_feats: torch.Tensor, weights: torch.Tensor) -> torch.Tensor | None:
    """The fine prototype (C) of one sample: ``exo_feats`` E×C×h×w pooled by each image's
    ROI ``weights`` (E×h×w, from :func:`roi_weights`; an all-zero map = no hand there),
    averaged over the images that have one; None when none has."""
    mass = weights.flatten(1).sum(1)
    has = mass > 0.5  # the disc (mostly) inside this view
    if not bool(has.any()):
        return None
    w = weights[has] / mass[has].view(-1, 1, 1)
    pooled = torch.einsum("echw,ehw->ec", exo_feats[has].float(), w.float())
    return pooled.mean(0).detach()
