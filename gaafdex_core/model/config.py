"""The training configuration: every setting of a run, validated, with the help text that the
``gaafdex train`` flags are made from (no torch here, so the command line starts fast)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from gaafdex_core.data.corrections import DEFAULT_HOLDOUT_EVERY
from gaafdex_core.errors import InputError
from gaafdex_core.funcfinger import FUNC_RULES

#: The backbones a run can use (gaafdex_core.model.backbone loads them).
BACKBONES = ("dinov2_vits14", "dino_vits16")
#: Their depth: the blocks whose keys the heads can read are 1 … DEPTH, the last the paper's.
DEPTH = 12
OPTIMIZERS = ("locate", "sgd", "adamw")
#: LOCATE's schedule (``get_optimizer``): the learning rate ÷ 10 every 5 epochs
LOCATE_STEP_EPOCHS, LOCATE_STEP_GAMMA = 5, 0.1
CONCENTRATIONS = ("all-classes", "task")
PROTO_SPACES = ("frozen", "frozen-centred", "projected")
MLPS = ("locate", "ours")  # the shared MLPs of gaafdex_core.model.heads
PART_SELECT_MODES = ("locate", "soft", "cam")  # the modes of gaafdex_core.model.prototypes
KMEANS_INITS = ("random", "k-means++")  # PartSelect's k-means seeding (prototypes.kmeans)
RESIZE_ASPECTS = ("keep", "squash")
GESTURE_HEADS = ("fc", "mlp")  # the gesture heads of gaafdex_core.model.heads

#: Our recipe (before issue 11, the only one): every departure from the paper is a named
#: option of TrainConfig, and this is all of them at once. With P() 256 wide it trains the
#: demo checkpoint's first stage (scripts/train_demo.sh; docs/model.md). Two of them measured
#: worse than the paper's, each put back alone: no crop and the task-map concentration loss
#: (docs/decisions.md).
OUR_RECIPE: dict[str, Any] = {
    "image_size": 224, "resize": 224, "optimizer": "adamw", "lr": 5e-4, "weight_decay": 1e-4,
    "batch_size": 8, "concentration": "task", "proto_space": "projected", "part_select": "soft",
    "func_rule": "first-extended", "roi_radius_px": 0.06 * 16 * 14, "width": 128,
    "norm": False, "gesture_head": "mlp", "mlp": "ours", "resize_aspect": "squash",
    "kmeans_init": "k-means++", "kmeans_iters": 20}


def is_key_block(value: object, depth: int = DEPTH) -> bool:
    """Whether ``value`` names a block of a ``depth``-block backbone (an int 1 … depth)."""
    return isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= depth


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
    key_block: int = _setting(DEPTH, f"the backbone block (1 … {DEPTH}) whose attention keys the "
                              f"heads read: {DEPTH}, the last (the paper's) | a middle one (ours: "
                              "its keys tell a tool's parts apart better, docs/model.md); with "
                              "--init, the checkpoint's")
    image_size: int = _setting(448, "input side in pixels: the random crop's in training, "
                               "and inference's (a multiple of the patch size)")
    resize: int = _setting(512, "side the images are resized to before the random crop "
                           "(cached at the nearest multiple of the patch; = --image-size: "
                           "no crop, the image squashed to a square)")
    resize_aspect: str = _setting("keep", "keep (LOCATE's: the shorter side resized to "
                                  "--resize, the aspect kept, at the dataset's median aspect) | "
                                  "squash (ours before issue 36: a --resize square)",
                                  choices=RESIZE_ASPECTS)
    epochs: int = _setting(15, "epochs to train (LOCATE's 15)")
    batch_size: int = _setting(16, "egocentric images per step")
    optimizer: str = _setting("locate", "locate (LOCATE's SGD: Nesterov momentum 0.9, biases "
                              "2× the learning rate, the MLP and classifier layers 10× (weights) "
                              "and 20× (biases), ÷10 every 5 epochs) | sgd (one plain group, "
                              "momentum 0.9, no schedule: our first reading) | adamw (ours)",
                              choices=OPTIMIZERS)
    lr: float = _setting(1e-3, "learning rate")
    weight_decay: float = _setting(5e-4, "weight decay")
    num_exo: int = _setting(3, "exocentric images per egocentric one")
    views: int = _setting(2, "cached views per image (plain, flipped)", choices=(1, 2))
    seed: int = _setting(0, "seed of every random choice")
    device: str = _setting("cpu", "cpu | cuda")
    alpha: float = _setting(0.5, "margin of the prototype losses (α)")
    lam: float = _setting(0.07, "weight of the concentration loss (λc)")
    concentration: str = _setting("all-classes", "all-classes (the paper's: summed over the "
                                  "classes' maps) | task (ours: the task's map only)",
                                  choices=CONCENTRATIONS)
    proto_from_epoch: int = _setting(1, "first epoch (from 0) with the prototype losses")
    proto_space: str = _setting("frozen-centred", "features L_cos pools and compares: "
                                "frozen-centred (the paper's frozen keys less the key "
                                "projection's bias, which moves no attention weight: with it "
                                "L_cos is zero by construction, docs/decisions.md) | frozen "
                                "(the keys, bias included: the paper's letter) | projected "
                                "(ours: the centred output of the trainable MLP)",
                                choices=PROTO_SPACES)
    part_select: str = _setting("locate", "PartSelect: locate (the paper's) | soft (ours) | "
                                "cam (no PartSelect: the CAM-weighted mean)",
                                choices=PART_SELECT_MODES)
    kmeans_k: int = _setting(3, "PartSelect's k-means clusters")
    kmeans_iters: int = _setting(300, "PartSelect's k-means: at most this many Lloyd "
                                 "iterations, fewer once no point changes cluster (LOCATE's "
                                 "300; ours before issue 36: 20)")
    kmeans_init: str = _setting("random", "PartSelect's k-means seeding: random (LOCATE's: k "
                                "distinct random points) | k-means++ (ours before issue 36)",
                                choices=KMEANS_INITS)
    func_rule: str = _setting("paper", "FuncExtract's rule: paper | first-extended (ours)",
                              choices=FUNC_RULES)
    tau: float = _setting(0.9, "FuncExtract's τ, the paper's cosine threshold for parallel "
                          "fingers")
    tau_deg: float = _setting(30.0, "τ in degrees of the first-extended rule")
    roi_radius_px: float = _setting(60.0, "fine ROI radius r in pixels at the input size")
    width: int = _setting(384, "the conv width of P()")
    norm: bool = _setting(True, "no BatchNorm in P() (ours)", flag="--no-norm")
    gesture_head: str = _setting("fc", "fc (the paper's: one layer on f_hand-ego) | mlp (ours)",
                                 choices=GESTURE_HEADS)
    mlp: str = _setting("locate", "the shared MLP: locate (LOCATE's: LayerNorm, 4× hidden) | "
                        "ours (no LayerNorm, hidden = width of the keys)", choices=MLPS)
    val_every: int = _setting(10, "hold out every N-th egocentric training image per task × "
                              "tool for checkpoint selection")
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
    negatives: str | None = _setting(None, "a folder of negative crops (`gaafdex synth "
                                     "negatives`; ours): their task logits are pushed towards "
                                     "no task (outlier exposure)", metavar="DIR")
    negative_weight: float = _setting(0.5, "weight of the negatives' outlier-exposure loss")
    negative_batch: int = _setting(8, "negative crops per step")

    def __post_init__(self) -> None:
        positive = ("image_size", "resize", "epochs", "batch_size", "num_exo", "views",
                    "kmeans_k", "kmeans_iters", "width", "correction_batch", "val_every",
                    "negative_batch")
        for name in positive:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise InputError(None, name, "a positive integer", value)
        for name in ("lr", "tau_deg", "roi_radius_px", "correction_weight", "negative_weight"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise InputError(None, name, "a positive number", value)
        if not isinstance(self.tau, int | float) or not -1 <= self.tau <= 1:
            raise InputError(None, "tau", "a cosine in [-1, 1]", self.tau)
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
        if not is_key_block(self.key_block):
            raise InputError(None, "key_block", f"a backbone block 1 … {DEPTH}", self.key_block)
        if self.resize < self.image_size:
            raise InputError(None, "resize", f"at least --image-size ({self.image_size})",
                             self.resize)
        if not (self.device == "cpu" or self.device.startswith("cuda")):
            raise InputError(None, "device", "cpu or cuda[:N]", self.device)
