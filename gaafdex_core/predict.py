"""Prediction: a checkpoint + the frozen backbone → heatmaps, gesture scores and a grasp."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError
from gaafdex_core.grasp import GraspProposal, propose_grasp
from gaafdex_core.hand.model import InspireHand
from gaafdex_core.model.backbone import cache_dir, load_backbone, native_bf16
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT, load_checkpoint
from gaafdex_core.model.inference import image_maps


class Predictor:
    """GAAF-Dex inference. ``checkpoint`` defaults to the demo checkpoint; ``backbone_weights``
    is needed for a checkpoint trained on DINO ViT-S/16; ``autocast`` runs the backbone in
    bf16 (default: where the device computes bf16 natively, :func:`native_bf16`)."""

    def __init__(self, checkpoint: str | Path | None = None, *, device: str = "cpu",
                 backbone_weights: str | Path | None = None,
                 autocast: bool | None = None) -> None:
        self.checkpoint = load_checkpoint(checkpoint or DEMO_CHECKPOINT, device=device)
        self.heads = self.checkpoint.heads
        self.device = device
        self.autocast = native_bf16(device) if autocast is None else autocast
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

    @property
    def version(self) -> str:
        """The checkpoint's name and weights hash (what records store)."""
        return self.checkpoint.version

    def maps(self, rgb: np.ndarray, task: str) -> dict[str, np.ndarray]:
        """Fine and coarse heatmaps (H×W in [0, 1], the image's size) and gesture scores."""
        return image_maps(self.backbone, self.heads, rgb, task, image_size=self.image_size,
                          device=self.device, autocast=self.autocast)

    def predict(self, capture: RGBDCapture, task: str, *, hand: InspireHand | None = None
                ) -> tuple[GraspProposal, dict[str, np.ndarray]]:
        """The grasp proposal for a capture and task, and the maps it came from."""
        m = self.maps(capture.color, task)
        gid = int(np.argmax(m["gesture_scores"]))
        proposal = propose_grasp(capture, m["fine"], task, gesture_id=gid, hand=hand,
                                 gesture_scores=[float(x) for x in m["gesture_scores"]],
                                 model=self.name, source=capture.source)
        return proposal, m
