"""The GAAF-Dex heads over frozen backbone keys: shared residual MLP, exocentric, coarse
egocentric and fine (functional-finger) conv branches P(), class-aware 1×1 convs, and the
gesture head. (The prototypes they are trained toward: :mod:`gaafdex_core.model.prototypes`.)

The paper's P() is two 3×3 convs, each followed by a normalisation layer and a ReLU
(LOCATE's: BatchNorm, 384 wide); its gesture head is one FC layer on ``f_hand-ego``, the
coarse egocentric features pooled by the task CAM. A checkpoint records which heads it has
(``HeadsConfig``); the defaults of ``HeadsConfig`` are those of the first checkpoints (no
normalisation, the MLP gesture head), so that every checkpoint still loads.

Notation as in :mod:`gaafdex_core.model.backbone`: B batch, E exocentric images per sample,
C = 384 feature channels, h×w the patch grid, T = 6 tasks, G = 14 gestures.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from gaafdex_core.model.config import GESTURE_HEADS, MLPS

ARCHITECTURE = "gaafdex-heads-v1"


@dataclass(frozen=True)
class HeadsConfig:
    """Sizes of the heads (what a checkpoint's JSON records)."""

    dim: int = 384
    width: int = 128
    num_tasks: int = 6
    num_gestures: int = 14
    norm: bool = False  # BatchNorm after each 3×3 conv of P() (the paper's)
    gesture_head: str = "mlp"  # "fc": the paper's FC on f_hand-ego; "mlp": ours
    #: the shared MLP: "locate" (LayerNorm, 4× hidden, LOCATE's) | "ours" (no LayerNorm,
    #: hidden = dim: the first checkpoints')
    mlp: str = "ours"

    def __post_init__(self) -> None:
        if self.gesture_head not in GESTURE_HEADS:
            raise ValueError(f"gesture_head: expected one of {GESTURE_HEADS}, got "
                             f"{self.gesture_head!r}")
        if self.mlp not in MLPS:
            raise ValueError(f"mlp: expected one of {MLPS}, got {self.mlp!r}")

    def to_json(self) -> dict:
        return asdict(self)


class ResidualMLP(nn.Module):
    """x + MLP(x) per patch, the shared projection: ``kind`` "locate" is LOCATE's (LayerNorm →
    dim → 4·dim → GELU → dim), "ours" the first checkpoints' (dim → dim → GELU → dim, no
    LayerNorm)."""

    def __init__(self, dim: int, kind: str = "locate") -> None:
        super().__init__()
        hidden = 4 * dim if kind == "locate" else dim
        self.norm: nn.Module = nn.LayerNorm(dim) if kind == "locate" else nn.Identity()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: B×C×h×w → B×C×h×w."""
        t = x.permute(0, 2, 3, 1)
        t = t + self.fc2(F.gelu(self.fc1(self.norm(t))))
        return t.permute(0, 3, 1, 2)


def conv_branch(dim: int, width: int, norm: bool) -> nn.Sequential:
    """P(): two 3×3 conv (+ BatchNorm when ``norm``) + ReLU layers."""
    layers: list[nn.Module] = []
    for c_in in (dim, width):
        layers.append(nn.Conv2d(c_in, width, 3, padding=1))
        if norm:
            layers.append(nn.BatchNorm2d(width))
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class GAAFDexHeads(nn.Module):
    """Everything of GAAF-Dex that trains (the backbone is frozen)."""

    def __init__(self, config: HeadsConfig = HeadsConfig()) -> None:
        super().__init__()
        self.config = config
        c, w = config.dim, config.width
        self.proj = ResidualMLP(c, config.mlp)
        self.exo_branch = conv_branch(c, w, config.norm)
        self.ego_branch = conv_branch(c, w, config.norm)
        self.fine_branch = conv_branch(c, w, config.norm)
        self.coarse_cls = nn.Conv2d(w, config.num_tasks, 1)  # shared by exo and ego
        self.fine_cls = nn.Conv2d(w, config.num_tasks, 1)
        self.gesture: nn.Module
        if config.gesture_head == "fc":
            self.gesture = nn.Linear(w, config.num_gestures)
        else:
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
        their task logits, the task CAMs' pooling weights (B×h×w, min–max normalised, summing
        to 1: what MAP() pools features by), gesture logits (B×G), and ``proj``, the centred
        projected features."""
        return self.ego_task(self.ego_shared(keys), task)

    def ego_shared(self, keys: torch.Tensor) -> dict[str, torch.Tensor]:
        """What :meth:`ego` computes before the task is known (every task reads it): the
        projected features, the branches' features and all T classes' CAMs."""
        proj = self.proj(keys)
        coarse_feat = self.ego_branch(proj)
        fine_feat = self.fine_branch(proj)
        return {"proj": proj, "coarse_feat": coarse_feat,
                "coarse_cam": self.coarse_cls(coarse_feat), "fine_cam": self.fine_cls(fine_feat)}

    def ego_task(self, shared: dict[str, torch.Tensor], task: torch.Tensor
                 ) -> dict[str, torch.Tensor]:
        """:meth:`ego`'s outputs for ``task`` from :meth:`ego_shared`'s."""
        proj, coarse_feat = shared["proj"], shared["coarse_feat"]
        coarse_cam, fine_cam = shared["coarse_cam"], shared["fine_cam"]
        idx = task.view(-1, 1, 1, 1).expand(-1, 1, *coarse_cam.shape[2:])
        coarse_t = coarse_cam.gather(1, idx)[:, 0]
        fine_t = fine_cam.gather(1, idx)[:, 0]
        coarse_w = _spatial_weights(coarse_t)
        fine_w = _spatial_weights(fine_t)
        pooled = torch.einsum("bchw,bhw->bc", coarse_feat, coarse_w)  # f_hand-ego
        if self.config.gesture_head == "fc":
            gesture = self.gesture(pooled)
        else:
            onehot = F.one_hot(task, self.config.num_tasks).float()
            gesture = self.gesture(torch.cat([pooled, coarse_feat.mean(dim=(2, 3)), onehot], 1))
        return {
            "proj": _centred(proj), "coarse_cam": coarse_cam, "fine_cam": fine_cam,
            "coarse_logits": coarse_cam.mean(dim=(2, 3)), "fine_logits": fine_cam.mean(dim=(2, 3)),
            "coarse_task_cam": coarse_t, "fine_task_cam": fine_t,
            "coarse_w": coarse_w, "fine_w": fine_w, "gesture_logits": gesture,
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
