"""Which object candidate is the named tool (ours; the paper has no such step): a linear
classifier (multinomial logistic regression, classes balanced, L2-regularised) over the
frozen backbone's crop features — its CLS token and its mean patch token, each L2-normalised,
concatenated — fitted on labelled crops: synthetic tools, the real annotated tools of
``data/real/``, and crops of objects that are no tool (class ``none``). A candidate's crop is
the heads' crop with everything outside its box filled (the ``box`` context, ours: in
clutter the square crop of a small or thin object holds its neighbours).

``gaafdex predict --tool T`` with no object named chooses the candidate with the highest
P(T) × the heads' task score (measured against P(T) alone, class means and the task score
alone: ``benchmarks/tool_id.py``, docs/real.md; the others are ``--choose-by``'s options);
with no tool named the task score chooses, as before (the classifier's P(any tool of the
task) measured no better). With ``gesture_from="tool"`` (ours, ``--gesture-from tool``) and
no tool named, the gesture is the one FAH pairs with the task and the chosen object's
likeliest tool (:meth:`ToolClassifier.task_gesture`) instead of the heads' likeliest. The
classifier ships beside the checkpoint as ``<stem>.tools.json`` (plain numbers, checked when
read; never unpickled).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gaafdex_core.errors import InputError
from gaafdex_core.io import atomic_write_bytes, beside_checkpoint, read_json
from gaafdex_core.model.backbone import IMAGENET_MEAN, ViT, normalise
from gaafdex_core.model.features import view_image
from gaafdex_core.taxonomy import TOOLS, check_tool, gesture_for

NONE = "none"
CLASSES: tuple[str, ...] = (*TOOLS, NONE)
#: the L2 penalty on the classifier's weights: chosen among 1e-1 … 1e-6 by the held-out
#: real and the synthetic choice rates (benchmarks/tool_id.py, docs/real.md)
WEIGHT_DECAY = 1e-4
#: the input side the crops are seen at
IMAGE_SIZE = 224
#: what a crop shows of the candidate's surroundings: ``box`` (ours, the default since
#: 2026-12-22: everything outside the candidate's box filled with the backbone's mean
#: colour, so that a neighbour in the crop does not vote) or ``crop`` (the heads' crop as it
#: is; a classifier file without the field was fitted so)
CONTEXTS = ("box", "crop")
#: the fill outside the box: the backbone's mean colour (ImageNet's), 0–255
FILL_RGB = tuple(round(255 * m) for m in IMAGENET_MEAN)
SCHEMA = 1


@torch.no_grad()
def crop_embeddings(backbone: ViT, crops: Sequence[np.ndarray], *, image_size: int = IMAGE_SIZE,
                    device: str = "cpu", batch: int = 8) -> np.ndarray:
    """N×2C unit vectors: each crop's CLS token and mean patch token (the last block's, after
    the final LayerNorm), each normalised, concatenated and normalised again."""
    out = []
    for s in range(0, len(crops), batch):
        x = np.stack([view_image(c, image_size, 0) for c in crops[s:s + batch]])
        tokens = backbone(normalise(torch.from_numpy(x)).to(device), tokens=True)["tokens"]
        tokens = tokens.float().cpu()
        cls = torch.nn.functional.normalize(tokens[:, 0], dim=1)
        mean = torch.nn.functional.normalize(tokens[:, 1:].mean(dim=1), dim=1)
        out.append(torch.nn.functional.normalize(torch.cat([cls, mean], dim=1), dim=1))
    return torch.cat(out).numpy() if out else np.zeros((0, 2 * backbone.dim), np.float32)


def box_only(image: np.ndarray, box: Sequence[int]) -> np.ndarray:
    """A copy of ``image`` (H×W×3) with every pixel outside ``box`` ([u0, v0, u1, v1], end
    exclusive) set to :data:`FILL_RGB` (the ``box`` context)."""
    u0, v0, u1, v1 = (int(x) for x in box)
    out = np.empty_like(image)
    out[:] = np.asarray(FILL_RGB, dtype=image.dtype)
    out[v0:v1, u0:u1] = image[v0:v1, u0:u1]
    return out


@dataclass(frozen=True)
class ToolClassifier:
    """Class scores ``embedding · weights[k] + bias[k]`` (K classes seen in fitting), and how
    many crops each class had."""

    classes: tuple[str, ...]
    weights: np.ndarray  # K×D
    bias: np.ndarray  # K
    counts: tuple[int, ...]
    backbone: str
    image_size: int = IMAGE_SIZE
    #: what its crops came from (``synthetic`` and the real sources): a real source named
    #: here is in-sample for it
    sources: tuple[str, ...] = ()
    #: what its crops showed around the candidate (:data:`CONTEXTS`)
    context: str = "crop"

    def probabilities(self, embeddings: np.ndarray) -> np.ndarray:
        """N×K class probabilities of crops' embeddings (a softmax)."""
        logits = np.asarray(embeddings, dtype=np.float64) @ self.weights.T + self.bias
        logits -= logits.max(axis=1, keepdims=True)
        p = np.exp(logits)
        return p / p.sum(axis=1, keepdims=True)

    def tool_scores(self, embeddings: np.ndarray, tool: str) -> np.ndarray:
        """Per crop, the probability that it shows ``tool`` (0 when no crop of it was seen)."""
        check_tool(tool)
        if tool not in self.classes:
            return np.zeros(len(embeddings))
        return self.probabilities(embeddings)[:, self.classes.index(tool)]

    def top(self, embedding: np.ndarray, k: int = 3) -> dict[str, float]:
        """The ``k`` likeliest classes of one crop, with their probabilities."""
        p = self.probabilities(np.asarray(embedding)[None])[0]
        return {self.classes[i]: round(float(p[i]), 4) for i in np.argsort(-p)[:k]}

    def task_gesture(self, embedding: np.ndarray, task: str) -> tuple[int, str, float] | None:
        """The gesture FAH pairs with ``task`` and the likeliest tool class of one crop that
        goes with the task (``none`` passed over), with that tool and its probability; None
        when no class seen goes with it (``Predictor(gesture_from="tool")``)."""
        p = self.probabilities(np.asarray(embedding)[None])[0]
        for i in np.argsort(-p):
            tool = self.classes[i]
            gid = None if tool == NONE else gesture_for(task, tool)
            if gid is not None:
                return gid, tool, float(p[i])
        return None

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (numbers rounded to 6 decimals)."""
        return {"schema": SCHEMA, "backbone": self.backbone, "image_size": self.image_size,
                "classes": list(self.classes), "counts": list(self.counts),
                "sources": list(self.sources), "context": self.context,
                "bias": np.round(self.bias, 6).tolist(),
                "weights": np.round(self.weights, 6).tolist()}

    def save(self, path: str | Path) -> Path:
        """Write as JSON (atomically), one class's weights a line."""
        doc = self.to_json()
        rows = doc.pop("weights")
        head = json.dumps(doc, indent=1)[:-2]
        text = head + ',\n "weights": [\n' + ",\n".join(json.dumps(r) for r in rows) + "\n ]\n}\n"
        return atomic_write_bytes(Path(path), text.encode())


def fit_classifier(embeddings: np.ndarray, labels: Sequence[str], *, backbone: str,
                   image_size: int = IMAGE_SIZE, weight_decay: float = WEIGHT_DECAY,
                   sources: Sequence[str] = (), context: str = CONTEXTS[0]) -> ToolClassifier:
    """Multinomial logistic regression on labelled embeddings (labels among
    :data:`CLASSES`): each class weighted by the inverse of its count, L2 ``weight_decay`` on
    the weights, solved by L-BFGS (deterministic). ``context``: what the crops showed
    (:data:`CONTEXTS`), recorded for the crops it will be asked about."""
    if context not in CONTEXTS:
        raise InputError(None, "context", " or ".join(CONTEXTS), context)
    labels = list(labels)
    bad = sorted(set(labels) - set(CLASSES))
    if bad:
        raise InputError(None, "labels", f"classes among {', '.join(CLASSES)}", bad)
    if len(labels) != len(embeddings) or not labels:
        raise InputError(None, "embeddings", "one embedding per label, at least one",
                         f"{len(embeddings)} embeddings, {len(labels)} labels")
    classes = tuple(c for c in CLASSES if c in labels)
    y = torch.tensor([classes.index(lab) for lab in labels])
    x = torch.tensor(np.asarray(embeddings), dtype=torch.float64)
    counts = torch.bincount(y, minlength=len(classes)).double()
    w = (1.0 / counts)[y]
    w = w / w.sum()
    weights = torch.zeros((len(classes), x.shape[1]), dtype=torch.float64, requires_grad=True)
    bias = torch.zeros(len(classes), dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([weights, bias], max_iter=300, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        ce = torch.nn.functional.cross_entropy(x @ weights.T + bias, y, reduction="none")
        loss = (ce * w).sum() + weight_decay * (weights ** 2).sum()
        loss.backward()
        return loss
    opt.step(closure)
    return ToolClassifier(classes, weights.detach().numpy().astype(np.float32),
                          bias.detach().numpy().astype(np.float32),
                          tuple(int(n) for n in counts.tolist()), backbone, image_size,
                          tuple(sources), context)


def load_classifier(path: str | Path) -> ToolClassifier:
    """Read ``<stem>.tools.json``; every field checked (an :class:`InputError` naming it)."""
    path = Path(path)
    doc = read_json(path)
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise InputError(path, "schema", str(SCHEMA),
                         doc.get("schema") if isinstance(doc, dict) else doc)
    classes = doc.get("classes")
    if not (isinstance(classes, list) and classes and len(set(classes)) == len(classes)
            and all(c in CLASSES for c in classes)):
        raise InputError(path, "classes", f"distinct classes among {', '.join(CLASSES)}",
                         classes)
    arrays = {}
    for key, ndim in (("weights", 2), ("bias", 1)):
        raw = np.asarray(doc.get(key)) if isinstance(doc.get(key), list) else None
        if raw is None or raw.dtype.kind not in "iuf" or raw.ndim != ndim \
                or len(raw) != len(classes) or not np.isfinite(raw).all():
            raise InputError(path, key, f"{len(classes)} rows of finite numbers",
                             "another shape or kind")
        arrays[key] = raw.astype(np.float32)
    if not 1 <= arrays["weights"].shape[1] <= 8192:
        raise InputError(path, "weights", "1…8192 columns", arrays["weights"].shape[1])
    counts = doc.get("counts")
    if not (isinstance(counts, list) and len(counts) == len(classes)
            and all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in counts)):
        raise InputError(path, "counts", "a positive count per class", counts)
    size = doc.get("image_size")
    if isinstance(size, bool) or not isinstance(size, int) or not 14 <= size <= 2048:
        raise InputError(path, "image_size", "an input side 14…2048", size)
    if not isinstance(doc.get("backbone"), str):
        raise InputError(path, "backbone", "the backbone's id", doc.get("backbone"))
    sources = doc.get("sources", [])
    if not (isinstance(sources, list) and all(isinstance(x, str) for x in sources)):
        raise InputError(path, "sources", "a list of source names", sources)
    context = doc.get("context", "crop")  # the files before the field: the plain crop
    if context not in CONTEXTS:
        raise InputError(path, "context", " or ".join(CONTEXTS), context)
    return ToolClassifier(tuple(classes), arrays["weights"], arrays["bias"], tuple(counts),
                          doc["backbone"], size, tuple(sources), context)


def classifier_path(checkpoint: str | Path) -> Path:
    """Where a checkpoint's tool classifier is: ``<stem>.tools.json`` beside it."""
    return beside_checkpoint(checkpoint, ".tools.json")
