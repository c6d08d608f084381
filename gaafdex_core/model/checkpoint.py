"""Checkpoints: the heads' tensors as safetensors plus a JSON config (never a pickle).

``<stem>.safetensors`` holds the heads (fp32, or fp16 for a shipped checkpoint);
``<stem>.json`` holds the architecture, its sizes, the backbone, the input size, the task
order, the training state and metrics; ``<stem>.optim.safetensors`` (training only) the
optimizer's moments.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from gaafdex_core.assets import demo_checkpoint
from gaafdex_core.errors import InputError
from gaafdex_core.io import atomic_write, write_json
from gaafdex_core.model.config import DEPTH, is_key_block
from gaafdex_core.model.heads import ARCHITECTURE, GAAFDexHeads, HeadsConfig
from gaafdex_core.model.state import load_state_checked
from gaafdex_core.taxonomy import TASKS

DEMO_CHECKPOINT = demo_checkpoint()


@dataclass
class Checkpoint:
    """A loaded checkpoint: the heads and what the JSON says about them."""

    heads: GAAFDexHeads
    backbone: str
    image_size: int
    meta: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None
    sha256: str | None = None  # of the .safetensors file: which weights exactly
    key_block: int = DEPTH  # the backbone block whose keys the heads read (the last)

    @property
    def name(self) -> str:
        """A short name for people: the file stem and the epoch."""
        stem = self.path.name if self.path else "checkpoint"
        return f"{stem} (epoch {self.meta.get('epoch', '?')})"

    @property
    def version(self) -> str:
        """The name and the weights' hash, for records: ``gaafdex_demo (epoch 9) sha256:…``."""
        return f"{self.name} sha256:{(self.sha256 or '?')[:12]}"


def stem_of(path: str | Path) -> Path:
    """``run/best.safetensors`` or ``run/best.json`` or ``run/best`` → ``run/best``."""
    p = Path(path)
    for suffix in (".safetensors", ".json"):
        if p.name.endswith(suffix):
            return p.with_name(p.name[: -len(suffix)])
    return p


def save_checkpoint(stem: str | Path, heads: GAAFDexHeads, *, backbone: str, image_size: int,
                    meta: dict[str, Any], optimizer: torch.optim.Optimizer | None = None,
                    half: bool = False, key_block: int = DEPTH) -> Path:
    """Write ``stem``'s files (each atomically); ``key_block``: the backbone block whose keys
    the heads read (written only when it is not the last)."""
    from safetensors.torch import save_file

    stem = stem_of(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: (v.half() if half else v.float()).contiguous().cpu()
               for k, v in heads.state_dict().items()}
    atomic_write(stem.with_suffix(".safetensors"), lambda p: save_file(tensors, str(p)))
    config = {"architecture": ARCHITECTURE, "heads": heads.config.to_json(),
              "backbone": backbone, "image_size": image_size, "tasks": list(TASKS),
              "dtype": "float16" if half else "float32", **meta}
    if key_block != DEPTH:
        config["key_block"] = key_block
    if optimizer is not None:
        state, groups = _optimizer_tensors(optimizer)
        atomic_write(stem.with_suffix(".optim.safetensors"),
                     lambda p: save_file(state, str(p)))
        config["optimizer_param_groups"] = groups
    write_json(stem.with_suffix(".json"), config)
    return stem


def _optimizer_tensors(optimizer: torch.optim.Optimizer) -> tuple[dict, list]:
    sd = optimizer.state_dict()
    tensors = {}
    for pid, st in sd["state"].items():
        for name, value in st.items():
            t = value if torch.is_tensor(value) else torch.tensor(value)
            tensors[f"{pid}.{name}"] = t.contiguous().cpu()
    return tensors, sd["param_groups"]


def load_optimizer_state(stem: str | Path, optimizer: torch.optim.Optimizer) -> None:
    """Restore an optimizer saved by :func:`save_checkpoint`."""
    from safetensors.torch import load_file

    stem = stem_of(stem)
    meta = json.loads(stem.with_suffix(".json").read_text())
    tensors = load_file(str(stem.with_suffix(".optim.safetensors")))
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = value
    optimizer.load_state_dict({"state": state, "param_groups": meta["optimizer_param_groups"]})


def check_device(device: str, flag: str = "--device") -> str:
    """A torch device this machine has (``cuda`` without a CUDA GPU, or ``cuda:3`` on a
    machine with two, is an :class:`InputError` naming the flag)."""
    import torch

    if device.startswith("cuda"):
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        index = int(device.partition(":")[2] or 0)
        if index >= count:
            raise InputError(None, flag, "a device this machine has (torch sees "
                             f"{count or 'no'} CUDA GPU{'' if count == 1 else 's'}; use cpu)",
                             device)
    return device


def load_checkpoint(path: str | Path, *, device: str = "cpu") -> Checkpoint:
    """Read and validate a checkpoint; a corrupt one, or one of another architecture, raises
    :class:`InputError` naming the file and the field."""
    check_device(device)
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    stem = stem_of(path)
    json_path, tensor_path = stem.with_suffix(".json"), stem.with_suffix(".safetensors")
    for p in (json_path, tensor_path):
        if not p.exists():
            raise InputError(p, None, "an existing checkpoint file (.json + .safetensors)",
                             "no such file")
    try:
        meta = json.loads(json_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(json_path, None, "valid JSON", str(err)) from None
    if not isinstance(meta, dict):
        raise InputError(json_path, None, "a JSON object", type(meta).__name__)
    if meta.get("architecture") != ARCHITECTURE:
        raise InputError(json_path, "architecture", f"'{ARCHITECTURE}'", meta.get("architecture"))
    if meta.get("tasks") != list(TASKS):
        raise InputError(json_path, "tasks", f"the task order {list(TASKS)}", meta.get("tasks"))
    try:
        config = HeadsConfig(**meta["heads"])
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(json_path, "heads", "dim, width, num_tasks, num_gestures (and "
                         "optionally norm, gesture_head, mlp)", str(err)) from None
    if not isinstance(config.norm, bool):
        raise InputError(json_path, "heads.norm", "true or false", config.norm)
    for key in ("backbone", "image_size"):
        if key not in meta:
            raise InputError(json_path, key, "a value", "the field is missing")
    size = meta["image_size"]
    if isinstance(size, bool) or not isinstance(size, int) or not 14 <= size <= 2048:
        raise InputError(json_path, "image_size", "an input side of 14 … 2048 pixels", size)
    key_block = meta.get("key_block", DEPTH)
    if not is_key_block(key_block):
        raise InputError(json_path, "key_block", f"a backbone block 1 … {DEPTH}", key_block)
    for key, (lo, hi) in (("dim", (1, 4096)), ("width", (1, 4096)), ("num_tasks", (1, 64)),
                          ("num_gestures", (1, 64))):
        value = getattr(config, key)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise InputError(json_path, f"heads.{key}", f"an integer {lo} … {hi}", value)
    try:
        tensors = load_file(str(tensor_path))
    except (SafetensorError, OSError, RuntimeError, ValueError) as err:
        raise InputError(tensor_path, None, "a safetensors file", str(err)) from None
    heads = GAAFDexHeads(config)
    load_state_checked(heads, tensors, tensor_path)
    heads.to(device).eval()
    import hashlib

    digest = hashlib.sha256(tensor_path.read_bytes()).hexdigest()
    return Checkpoint(heads, str(meta["backbone"]), int(meta["image_size"]), meta, stem, digest,
                      key_block)
