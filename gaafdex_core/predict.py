"""Prediction: a checkpoint + the frozen backbone → heatmaps, gesture scores and a grasp."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError
from gaafdex_core.grasp import GraspProposal, propose_grasp
from gaafdex_core.hand.model import InspireHand
from gaafdex_core.model.backbone import cache_dir, load_backbone
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT, load_checkpoint
from gaafdex_core.model.features import backbone_outputs, view_image
from gaafdex_core.model.heads import normalised_map
from gaafdex_core.taxonomy import TASKS, check_task


class Predictor:
    """GAAF-Dex inference. ``checkpoint`` defaults to the demo checkpoint in the repository;
    ``backbone_weights`` is needed for a checkpoint trained on DINO ViT-S/16; ``autocast``
    runs the backbone in bf16 (a third of the fp32 time on this CPU, benchmarks/model.py)."""

    def __init__(self, checkpoint: str | Path | None = None, *, device: str = "cpu",
                 backbone_weights: str | Path | None = None, autocast: bool = True) -> None:
        self.checkpoint = load_checkpoint(checkpoint or DEMO_CHECKPOINT, device=device)
        self.heads = self.checkpoint.heads
        self.device = device
        self.autocast = autocast
        self.image_size = self.checkpoint.image_size
        self.backbone = load_backbone(self.checkpoint.backbone, backbone_weights).to(device)
        self.backbone_id = f"{self.checkpoint.backbone}:{backbone_weights or 'embedded'}"
        self.feature_cache = cache_dir() / "features"
        if self.heads.config.dim != self.backbone.dim:
            raise InputError(self.checkpoint.path, "heads.dim",
                             f"the backbone's width {self.backbone.dim}", self.heads.config.dim)

    @property
    def name(self) -> str:
        """Model name and version, for people and correction records."""
        return f"GAAF-Dex {self.checkpoint.backbone} · {self.checkpoint.name}"

    @torch.no_grad()
    def maps(self, rgb: np.ndarray, task: str) -> dict[str, np.ndarray]:
        """Fine and coarse heatmaps (H×W in [0, 1], the image's size) and gesture scores."""
        from gaafdex_core.evaluate import upsample

        check_task(task)
        keys, _ = backbone_outputs(self.backbone, [view_image(rgb, self.image_size, 0)],
                                   self.device, autocast=self.autocast)
        t = torch.tensor([TASKS.index(task)], device=self.device)
        out = self.heads.ego(keys, t)
        h, w = rgb.shape[:2]
        fine = normalised_map(out["fine_task_cam"])[0].cpu().numpy()
        coarse = normalised_map(out["coarse_task_cam"])[0].cpu().numpy()
        return {"fine": np.clip(upsample(fine, (h, w)), 0, 1),
                "coarse": np.clip(upsample(coarse, (h, w)), 0, 1),
                "gesture_scores": out["gesture_logits"].softmax(1)[0].cpu().numpy()}

    def predict(self, capture: RGBDCapture, task: str, *, hand: InspireHand | None = None
                ) -> tuple[GraspProposal, dict[str, np.ndarray]]:
        """The grasp proposal for a capture and task, and the maps it came from."""
        m = self.maps(capture.color, task)
        gid = int(np.argmax(m["gesture_scores"]))
        proposal = propose_grasp(capture, m["fine"], task, gesture_id=gid, hand=hand,
                                 gesture_scores=[float(x) for x in m["gesture_scores"]],
                                 model=self.name, source=capture.source)
        return proposal, m
