"""The GAAF-Dex heads over frozen backbone keys: shared residual MLP, exocentric, coarse
egocentric and fine (functional-finger) conv branches, class-aware 1×1 convs, the gesture head,
and the two prototypes (PartSelect's coarse one, the fingertip's fine one).

Notation as in :mod:`gaafdex_core.model.backbone`: B batch, E exocentric images per sample,
C = 384 feature channels, h×w the patch grid, T = 6 tasks, G = 14 gestures.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

ARCHITECTURE = "gaafdex-heads-v1"


@dataclass(frozen=True)
class HeadsConfig:
    """Sizes of the heads (what a checkpoint's JSON records)."""

    dim: int = 384
    width: int = 128
    num_tasks: int = 6
    num_gestures: int = 14

    def to_json(self) -> dict:
        return asdict(self)


class ResidualMLP(nn.Module):
    """x + MLP(x) per patch: the shared projection of LOCATE and GAAF-Dex."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, dim)
        self.fc2 = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: B×C×h×w → B×C×h×w."""
        t = x.permute(0, 2, 3, 1)
        t = t + self.fc2(F.gelu(self.fc1(t)))
        return t.permute(0, 3, 1, 2)


def conv_branch(dim: int, width: int) -> nn.Sequential:
    """Two 3×3 conv + ReLU layers."""
    return nn.Sequential(nn.Conv2d(dim, width, 3, padding=1), nn.ReLU(inplace=True),
                         nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True))


class GAAFDexHeads(nn.Module):
    """Everything of GAAF-Dex that trains (the backbone is frozen)."""

    def __init__(self, config: HeadsConfig = HeadsConfig()) -> None:
        super().__init__()
        self.config = config
        c, w = config.dim, config.width
        self.proj = ResidualMLP(c)
        self.exo_branch = conv_branch(c, w)
        self.ego_branch = conv_branch(c, w)
        self.fine_branch = conv_branch(c, w)
        self.coarse_cls = nn.Conv2d(w, config.num_tasks, 1)  # shared by exo and ego
        self.fine_cls = nn.Conv2d(w, config.num_tasks, 1)
        self.gesture = nn.Sequential(
            nn.Linear(2 * w + config.num_tasks, 256), nn.ReLU(inplace=True),
            nn.Linear(256, config.num_gestures))

    def forward(self, ego_keys: torch.Tensor, task: torch.Tensor,
                exo_keys: torch.Tensor | None = None
                ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor] | None]:
        """Both views at once (what DistributedDataParallel needs to see)."""
        return self.ego(ego_keys, task), None if exo_keys is None else self.exo(exo_keys)

    def exo(self, keys: torch.Tensor) -> dict[str, torch.Tensor]:
        """Exocentric keys (B×C×h×w) → projected features, CAMs (B×T×h×w), task logits."""
        proj = self.proj(keys)
        feat = self.exo_branch(proj)
        cam = self.coarse_cls(feat)
        return {"proj": _centred(proj), "cam": cam, "logits": cam.mean(dim=(2, 3))}

    def ego(self, keys: torch.Tensor, task: torch.Tensor) -> dict[str, torch.Tensor]:
        """Egocentric keys (B×C×h×w) and task ids (B) → coarse and fine CAMs (B×T×h×w),
        their task logits, CAM-pooled embeddings (B×C) and gesture logits (B×G);
        ``proj`` is the centred projected features the embeddings pool."""
        proj = self.proj(keys)
        coarse_feat = self.ego_branch(proj)
        fine_feat = self.fine_branch(proj)
        coarse_cam = self.coarse_cls(coarse_feat)
        fine_cam = self.fine_cls(fine_feat)
        idx = task.view(-1, 1, 1, 1).expand(-1, 1, *coarse_cam.shape[2:])
        coarse_t = coarse_cam.gather(1, idx)[:, 0]
        fine_t = fine_cam.gather(1, idx)[:, 0]
        coarse_w = _spatial_weights(coarse_t)
        fine_w = _spatial_weights(fine_t)
        # embeddings pool the projected features, the space the prototypes live in
        centred = _centred(proj)
        coarse_emb = torch.einsum("bchw,bhw->bc", centred, coarse_w)
        fine_emb = torch.einsum("bchw,bhw->bc", centred, fine_w)
        pooled = torch.einsum("bchw,bhw->bc", coarse_feat, coarse_w)
        onehot = F.one_hot(task, self.config.num_tasks).float()
        gesture = self.gesture(torch.cat([pooled, coarse_feat.mean(dim=(2, 3)), onehot], 1))
        return {
            "proj": centred, "coarse_cam": coarse_cam, "fine_cam": fine_cam,
            "coarse_logits": coarse_cam.mean(dim=(2, 3)), "fine_logits": fine_cam.mean(dim=(2, 3)),
            "coarse_task_cam": coarse_t, "fine_task_cam": fine_t,
            "coarse_emb": coarse_emb, "fine_emb": fine_emb, "gesture_logits": gesture,
        }


def _centred(proj: torch.Tensor) -> torch.Tensor:
    """Projected features minus each image's mean feature (B×C×h×w).

    ViT keys share a large common component, so un-centred embeddings of any two images have
    a cosine near 1 and the prototype loss's margin (α = 0.5) would never be reached; centred,
    the cosine measures which part of the image the map pools.
    """
    return proj - proj.mean(dim=(2, 3), keepdim=True)


def _spatial_weights(cam: torch.Tensor) -> torch.Tensor:
    """B×h×w CAM → non-negative weights summing to 1 over each map (min–max, then sum)."""
    flat = cam.flatten(1)
    lo = flat.min(dim=1, keepdim=True).values
    hi = flat.max(dim=1, keepdim=True).values
    norm = (flat - lo) / (hi - lo + 1e-6)
    return (norm / (norm.sum(dim=1, keepdim=True) + 1e-6)).view_as(cam)


def normalised_map(cam: torch.Tensor) -> torch.Tensor:
    """B×h×w → B×h×w min–max normalised to [0, 1]."""
    flat = cam.flatten(1)
    lo = flat.min(dim=1, keepdim=True).values
    hi = flat.max(dim=1, keepdim=True).values
    return ((flat - lo) / (hi - lo + 1e-12)).view_as(cam)


# ---------------------------------------------------------------------------- prototypes


def kmeans(x: torch.Tensor, k: int, *, iters: int = 20, generator: torch.Generator | None = None
           ) -> tuple[torch.Tensor, torch.Tensor]:
    """K-means in torch with cosine-normalised features: x N×C → (centroids k×C, labels N).

    Initialised by k-means++ seeding from ``generator``; fewer points than k gives fewer
    centroids.
    """
    x = F.normalize(x, dim=1)
    n = x.shape[0]
    k = min(k, n)
    first = torch.randint(n, (1,), generator=generator, device=x.device)
    centroids = [x[first[0]]]
    for _ in range(1, k):
        d = torch.stack([1 - x @ c for c in centroids]).min(dim=0).values.clamp_min(0)
        probs = d / d.sum() if d.sum() > 0 else torch.full_like(d, 1.0 / n)
        nxt = torch.multinomial(probs, 1, generator=generator)
        centroids.append(x[nxt[0]])
    c = torch.stack(centroids)
    labels = torch.zeros(n, dtype=torch.long, device=x.device)
    for _ in range(iters):
        labels = (x @ c.T).argmax(dim=1)
        new = torch.stack([x[labels == j].mean(0) if (labels == j).any() else c[j]
                           for j in range(k)])
        new = F.normalize(new, dim=1)
        if torch.allclose(new, c, atol=1e-6):
            break
        c = new
    return c, labels


def part_select(exo_proj: torch.Tensor, exo_cam_task: torch.Tensor, ego_proj: torch.Tensor,
                ego_saliency: torch.Tensor, *, k: int = 3, top_frac: float = 0.3,
                generator: torch.Generator | None = None) -> torch.Tensor:
    """PartSelect: the coarse prototype (C) of one sample.

    ``exo_proj`` E×C×h×w and ``exo_cam_task`` E×h×w (the task's CAM) of its exocentric images;
    ``ego_proj`` C×h×w and ``ego_saliency`` h×w (DINO CLS attention) of its egocentric image.
    The most activated ``top_frac`` of exocentric features are clustered into ``k`` groups;
    each centroid's cosine-similarity map on the egocentric features is compared with the
    egocentric saliency, and the centroid whose map agrees best (the object part, not the
    hand or the background) is the prototype.
    """
    C = exo_proj.shape[1]
    feats = exo_proj.permute(0, 2, 3, 1).reshape(-1, C)
    act = exo_cam_task.reshape(-1)
    n = max(k, int(top_frac * act.numel()))
    top = act.topk(min(n, act.numel())).indices
    centroids, _ = kmeans(feats[top].detach(), k, generator=generator)
    ego = F.normalize(ego_proj.reshape(C, -1).T.detach(), dim=1)  # hw×C
    sal = ego_saliency.reshape(-1)
    sal = (sal - sal.min()) / (sal.max() - sal.min() + 1e-12)
    scores = []
    for c in centroids:
        sim = (ego @ c).clamp_min(0)
        sim = sim / (sim.max() + 1e-12)
        scores.append((sim * sal).sum() / (sim.sum() + 1e-12))
    return centroids[int(torch.stack(scores).argmax())]


def fine_prototype(exo_proj: torch.Tensor, tips: torch.Tensor, radius: float
                   ) -> torch.Tensor | None:
    """The fine prototype (C): the mean exocentric feature inside a circle of ``radius``
    (feature cells) around each functional fingertip. ``tips`` E×2 (x, y) in feature-grid
    coordinates, NaN where an image has no hand; None when no image has one."""
    E, _, h, w = exo_proj.shape
    yy, xx = torch.meshgrid(torch.arange(h, device=exo_proj.device),
                            torch.arange(w, device=exo_proj.device), indexing="ij")
    feats = []
    for e in range(E):
        if not torch.isfinite(tips[e]).all():
            continue
        mask = (xx - tips[e, 0]) ** 2 + (yy - tips[e, 1]) ** 2 <= radius ** 2
        if mask.any():
            feats.append(exo_proj[e][:, mask].mean(dim=1))
    if not feats:
        return None
    return torch.stack(feats).mean(0).detach()
