"""A few-shot part memory (ours, a named option; the paper has no such step): the frozen
backbone's keys of annotated real parts, per tool and task, that map a new crop of the tool
by nearest exemplars — the idea of one-shot affordance methods, here without training.

Built from labelled crops (:class:`~gaafdex_core.export.LabelledCrop`: the real annotations,
``gaafdex real memory``, or any export of corrections): each crop seen at
:data:`IMAGE_SIZE`, the keys of block :data:`BLOCK` of the backbone, centred on the crop's
mean token and L2-normalised. A part's tokens (its heatmap area-pooled to the token grid at
least :data:`PART_SHARE` of its maximum) are the positives; the object's other tokens (under
:data:`OTHER_SHARE`, inside the object's box) the negatives. A new crop's token scores
``mean of its TOP_K best cosines to the positives − the same to the negatives``, min–max
scaled: the map, where the model's fine map would be. Chosen on the real annotations of
real_adapt (leave one image out, then nested inside the learning curve: docs/real.md);
shipped as safetensors (tensors only, never unpickled) with a JSON header naming the
backbone, the block and the size.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import torch

from gaafdex_core.errors import InputError
from gaafdex_core.io import atomic_write_bytes
from gaafdex_core.model.backbone import ViT, normalise
from gaafdex_core.model.features import view_image
from gaafdex_core.taxonomy import check_task, check_tool

if TYPE_CHECKING:
    from gaafdex_core.export import LabelledCrop

#: the block whose keys are remembered (of 12: the middle blocks tell parts apart best,
#: docs/model.md "A middle block's keys"; 9 measured best on the real annotations)
BLOCK = 9
#: the input side the crops are seen at
IMAGE_SIZE = 224
#: a token belongs to the part at this share of the pooled heatmap's maximum …
PART_SHARE = 0.5
#: … and to the rest of the object under this one
OTHER_SHARE = 0.1
#: a token's similarity to a set: the mean of its best TOP_K cosines
TOP_K = 3
SCHEMA = 1


def crop_tokens(backbone: ViT, crops: Sequence[np.ndarray], *, block: int = BLOCK,
                image_size: int = IMAGE_SIZE, device: str = "cpu", batch: int = 8
                ) -> np.ndarray:
    """N×h×w×C float32: each crop's block-``block`` keys, centred on the crop's mean token and
    L2-normalised."""
    out = []
    for s in range(0, len(crops), batch):
        x = np.stack([view_image(c, image_size, 0) for c in crops[s:s + batch]])
        keys = backbone.keys_at(normalise(torch.from_numpy(x)).to(device), block).float().cpu()
        keys = keys.permute(0, 2, 3, 1)  # B×h×w×C
        keys = keys - keys.mean(dim=(1, 2), keepdim=True)
        out.append(torch.nn.functional.normalize(keys, dim=-1).numpy())
    g = image_size // backbone.patch_size
    return np.concatenate(out) if out else np.zeros((0, g, g, backbone.dim), np.float32)


def memory_path(checkpoint: str | Path) -> Path:
    """``<stem>.parts.safetensors`` beside a checkpoint's ``<stem>.json``: its own memory."""
    from gaafdex_core.io import beside_checkpoint

    return beside_checkpoint(checkpoint, ".parts.safetensors")


def pooled(heat: np.ndarray, grid: int) -> np.ndarray:
    """A map area-pooled to a grid×grid token grid, over its maximum (zeros stay zeros)."""
    m = cv2.resize(heat.astype(np.float32), (grid, grid), interpolation=cv2.INTER_AREA)
    return m / m.max() if m.max() > 0 else m


@dataclass
class PartMemory:
    """Per (tool, task): the exemplars' part tokens (P×C) and the objects' other tokens
    (N×C), unit vectors; what backbone, block and input size they are keys of."""

    parts: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]
    backbone: str
    block: int = BLOCK
    image_size: int = IMAGE_SIZE
    exemplars: int = 0
    sources: tuple[str, ...] = ()  # where the exemplars come from (real annotation sources)

    def has(self, tool: str | None, task: str) -> bool:
        return tool is not None and (tool, task) in self.parts

    def token_map(self, tokens: np.ndarray, tool: str, task: str) -> np.ndarray:
        """h×w in [0, 1]: a crop's tokens (h×w×C, :func:`crop_tokens`) scored against the
        part's exemplars."""
        pos, neg = self.parts[tool, task]
        h, w, c = tokens.shape
        flat = tokens.reshape(-1, c)

        def near(bank: np.ndarray) -> np.ndarray:
            if not len(bank):
                return np.zeros(len(flat), np.float32)
            sims = flat @ bank.T.astype(np.float32)
            k = min(TOP_K, sims.shape[1])
            return np.sort(sims, axis=1)[:, -k:].mean(axis=1)
        s = (near(pos) - near(neg)).reshape(h, w)
        return ((s - s.min()) / (np.ptp(s) + 1e-8)).astype(np.float32)

    def crop_map(self, tokens: np.ndarray, tool: str, task: str, size_hw: tuple[int, int]
                 ) -> np.ndarray:
        """:meth:`token_map` resized (bicubic, clipped) to the crop's size H×W."""
        m = cv2.resize(self.token_map(tokens, tool, task), (size_hw[1], size_hw[0]),
                       interpolation=cv2.INTER_CUBIC)
        return np.clip(m, 0.0, 1.0)

    def save(self, path: str | Path) -> Path:
        """Safetensors: ``<tool>/<task>/part`` and ``…/other`` (fp16), the header in the
        metadata."""
        from safetensors.numpy import save

        tensors = {}
        for (tool, task), (pos, neg) in sorted(self.parts.items()):
            tensors[f"{tool}/{task}/part"] = pos.astype(np.float16)
            tensors[f"{tool}/{task}/other"] = neg.astype(np.float16)
        meta = {"schema": SCHEMA, "backbone": self.backbone, "block": self.block,
                "image_size": self.image_size, "exemplars": self.exemplars,
                "sources": list(self.sources)}
        return atomic_write_bytes(path, save(tensors, metadata={"gaafdex_part_memory":
                                                                json.dumps(meta)}))


def build_part_memory(backbone: ViT, backbone_name: str, crops: Sequence[LabelledCrop], *,
                      sources: Sequence[str] = (), device: str = "cpu") -> PartMemory:
    """The memory of labelled crops (each crop's ``object_box`` bounds its negatives; none:
    the whole crop); ``sources``: where they come from, recorded."""
    tokens = crop_tokens(backbone, [c.image for c in crops], device=device)
    grid = tokens.shape[1]
    banks: dict[tuple[str, str], tuple[list[np.ndarray], list[np.ndarray]]] = {}
    for c, tok in zip(crops, tokens, strict=True):
        part = pooled(c.heatmap, grid)
        inside = np.ones(c.heatmap.shape, np.float32)
        if c.object_box is not None:
            inside[:] = 0
            u0, v0, u1, v1 = c.object_box
            inside[max(v0, 0):v1, max(u0, 0):u1] = 1
        obj = pooled(inside, grid) >= 0.5
        pos, neg = banks.setdefault((c.tool, c.task), ([], []))
        pos.append(tok[part >= PART_SHARE])
        neg.append(tok[obj & (part < OTHER_SHARE)])
    parts = {key: (np.concatenate(p), np.concatenate(n)) for key, (p, n) in banks.items()}
    return PartMemory(parts, backbone_name, exemplars=len(crops),
                      sources=tuple(sorted(set(sources))))


def load_part_memory(path: str | Path) -> PartMemory:
    """A memory file, every field checked (an :class:`InputError` naming the file and the
    field)."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise InputError(path, None, "a part memory file (gaafdex real memory)", "no such file")
    try:
        with safe_open(str(path), "np") as f:
            meta_text = (f.metadata() or {}).get("gaafdex_part_memory")
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError) as err:
        raise InputError(path, None, "a safetensors part memory", str(err)) from None
    try:
        meta = json.loads(meta_text or "")
    except json.JSONDecodeError:
        raise InputError(path, "gaafdex_part_memory", "the memory's JSON header",
                         meta_text) from None
    if not isinstance(meta, dict) or meta.get("schema") != SCHEMA:
        raise InputError(path, "schema", f"a part memory of schema {SCHEMA}", meta)
    for key, kind in (("backbone", str), ("block", int), ("image_size", int),
                      ("exemplars", int), ("sources", list)):
        if not isinstance(meta.get(key), kind):
            raise InputError(path, key, kind.__name__, meta.get(key))
    parts: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    dim = None
    for name, t in tensors.items():
        bits = name.split("/")
        if len(bits) != 3 or bits[2] not in ("part", "other"):
            raise InputError(path, name, "tensors named <tool>/<task>/part|other", name)
        check_tool(bits[0], source=str(path), field=name)
        check_task(bits[1], source=str(path), field=name)
        if t.ndim != 2 or not np.isfinite(t).all() or (dim is not None and t.shape[1] != dim):
            raise InputError(path, name, "finite unit vectors, one a row, of one width",
                             f"shape {t.shape}")
        dim = t.shape[1]
        parts.setdefault((bits[0], bits[1]), {})[bits[2]] = t.astype(np.float32)
    out: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
    for pair_key, pair in parts.items():
        if set(pair) != {"part", "other"} or not len(pair["part"]):
            raise InputError(path, "/".join(pair_key), "part tokens and other tokens",
                             sorted(pair))
        out[pair_key] = (pair["part"], pair["other"])
    return PartMemory(out, meta["backbone"], meta["block"], meta["image_size"],
                      meta["exemplars"], tuple(str(x) for x in meta["sources"]))
