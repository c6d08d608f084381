"""The training configuration: every setting of a run, validated, with the help text that the
``gaafdex train`` flags are made from (no torch here, so the command line starts fast)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from gaafdex_core.data.corrections import DEFAULT_HOLDOUT_EVERY
from gaafdex_core.errors import InputError

#: The backbones a run can use (gaafdex_core.model.backbone loads them).
BACKBONES = ("dinov2_vits14", "dino_vits16")


def _setting(default: Any, help: str, **metadata: Any) -> Any:
    return field(default=default, metadata={"help": help, **metadata})


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (written into each checkpoint). Each field's
    ``help`` is its ``gaafdex train`` flag's help; ``flag`` names a flag other than
    ``--field-name`` (a boolean one then turns the default off)."""

    data: str = field(metadata={"help": "an FAH-layout dataset folder"})
    out: str = field(metadata={"help": "the run folder (checkpoints, log)"})
    backbone: str = _setting("dinov2_vits14", " | ".join(BACKBONES), choices=BACKBONES)
    backbone_weights: str | None = _setting(None, "dino_vits16: the official checkpoint file")
    image_size: int = _setting(224, "input side in pixels (a multiple of the patch size)")
    epochs: int = _setting(8, "epochs to train")
    batch_size: int = _setting(8, "egocentric images per step")
    lr: float = _setting(5e-4, "AdamW learning rate")
    weight_decay: float = _setting(1e-4, "AdamW weight decay")
    num_exo: int = _setting(3, "exocentric images per egocentric one")
    views: int = _setting(2, "cached views per image (plain, flipped)", choices=(1, 2))
    seed: int = _setting(0, "seed of every random choice")
    device: str = _setting("cpu", "cpu | cuda")
    alpha: float = _setting(0.5, "margin of the prototype losses (α)")
    lam: float = _setting(0.07, "weight of the concentration loss (λ)")
    proto_from_epoch: int = _setting(1, "first epoch (from 0) with the prototype losses")
    kmeans_k: int = _setting(3, "PartSelect's k-means clusters")
    tau_deg: float = _setting(30.0, "FuncExtract's τ in degrees")
    roi_radius_frac: float = _setting(0.06, "fine ROI radius, fraction of the feature grid")
    width: int = _setting(128, "the heads' conv width")
    bf16: bool = _setting(True, "no bf16 autocast for the heads", flag="--fp32")
    cache: str | None = _setting(None, "feature cache folder (default "
                                 "~/.cache/gaafdex/features)")
    progress: bool = _setting(True, "no progress bars or per-epoch lines", flag="--quiet")
    corrections: str | None = _setting(None, "fine-tune on a review export too (needs "
                                       "--init)", metavar="REVIEW_DIR")
    correction_weight: float = _setting(1.0, "weight of the corrected-heatmap KLD and "
                                        "gesture losses")
    correction_batch: int = _setting(8, "correction records per step")
    holdout_every: int = _setting(DEFAULT_HOLDOUT_EVERY, "hold out every N-th correction "
                                  "per task × tool (0: none)")

    def __post_init__(self) -> None:
        positive = ("image_size", "epochs", "batch_size", "num_exo", "views", "kmeans_k",
                    "width", "correction_batch")
        for name in positive:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise InputError(None, name, "a positive integer", value)
        for name in ("lr", "tau_deg", "roi_radius_frac", "correction_weight"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise InputError(None, name, "a positive number", value)
        for name in ("weight_decay", "alpha", "lam"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise InputError(None, name, "a number ≥ 0", value)
        for name in ("proto_from_epoch", "holdout_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                raise InputError(None, name, "an integer ≥ 0", value)
        for name, meta in ((f.name, f.metadata) for f in fields(self)):
            if "choices" in meta and getattr(self, name) not in meta["choices"]:
                raise InputError(None, name, f"one of {', '.join(map(str, meta['choices']))}",
                                 getattr(self, name))
        if not (self.device == "cpu" or self.device.startswith("cuda")):
            raise InputError(None, "device", "cpu or cuda[:N]", self.device)
