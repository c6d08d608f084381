"""Prediction: a checkpoint + the frozen backbone → heatmaps, gesture scores and a grasp, on
the whole image or on one object of it.

On an object (a candidate of :mod:`gaafdex_core.objects`, or a box): the model sees a crop
centred on the object, a margin of its size around it (FAH's egocentric images show one tool
filling most of the frame; ``crop_margin``), of width : height ``crop_aspect`` (defaults
:data:`~gaafdex_core.objects.CROP_MARGIN` and :data:`~gaafdex_core.objects.CROP_ASPECT`);
the heatmap is mapped back to the full image and masked to the object (its mask, or the
box); the contact is taken from that object's depth only (the wrist's orientation still
avoids the whole scene's surfaces). With no object named and candidates given, every
candidate is scored for the task (the model's task score on its crop,
:func:`~gaafdex_core.model.inference.heads_maps`) and, by default when the checkpoint has a
tool classifier (``<stem>.tools.json``, :mod:`gaafdex_core.model.tool_id`) and a tool is
named, by P(tool) × the task score; the best one is chosen (``choose_by="tool-alone"``: by
P(tool) alone; ``"task"``: by the task score alone, the rule before the classifier).

With a part memory (``part_memory``, ours: :mod:`gaafdex_core.model.part_memory`) that holds
the tool (named, or the capture's) and the task, the fine map is the memory's, and the
proposal's ``model`` says so; the gesture and the object choice stay the heads'. Without
one, the checkpoint's own memory (``<stem>.parts.safetensors``) is a second opinion for the
confidence only (its ``maps_agree``): the map stays the heads'.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.confidence import find_calibration
from gaafdex_core.errors import InputError
from gaafdex_core.grasp import propose_grasp
from gaafdex_core.hand.model import InspireHand
from gaafdex_core.known_tools import KnownTool, load_tool_library
from gaafdex_core.model.backbone import backbone_id, cache_dir, load_backbone, native_bf16
from gaafdex_core.model.checkpoint import DEMO_CHECKPOINT, load_checkpoint
from gaafdex_core.model.inference import image_maps, images_keys, task_maps
from gaafdex_core.model.part_memory import (
    PartMemory,
    crop_tokens,
    load_part_memory,
    memory_path,
)
from gaafdex_core.model.tool_id import (
    CONTEXTS,
    IMAGE_SIZE,
    ToolClassifier,
    box_only,
    classifier_path,
    crop_embeddings,
    load_classifier,
)
from gaafdex_core.objects import (
    CROP_ASPECT,
    CROP_MARGIN,
    SceneObjects,
    Target,
    crop_box,
    crop_image,
    masked_heat,
    paste_map,
)
from gaafdex_core.objects.scene import SupportPlane
from gaafdex_core.proposal import GraspProposal
from gaafdex_core.registration import Registration
from gaafdex_core.taxonomy import GESTURE_FROM, check_task, check_tool, gesture_for

#: how a candidate is chosen with no object named but a tool (the first is the default)
CHOOSE_BY = ("tool", "tool-alone", "task")


class Predictor:
    """GAAF-Dex inference. ``checkpoint`` defaults to the demo checkpoint; ``backbone_weights``
    is needed for a checkpoint trained on DINO ViT-S/16; ``autocast`` runs the backbone in
    bf16 (default: where the device computes bf16 natively, :func:`native_bf16`).

    What the heads read of each image it sees (a capture, or an object's crop: the backbone's
    keys through the heads' task-free layers) is kept in a bounded LRU (``feature_cache``
    images, keyed by the pixels): every task reads it, so the six tasks of a capture cost one
    backbone pass and one pass of the heads' convolutions."""

    def __init__(self, checkpoint: str | Path | None = None, *, device: str = "cpu",
                 backbone_weights: str | Path | None = None,
                 autocast: bool | None = None, feature_cache: int = 64,
                 batch_size: int = 8, crop_margin: float = CROP_MARGIN,
                 crop_aspect: float = CROP_ASPECT, choose_by: str = "tool",
                 gesture_from: str = "heads", part_memory: str | Path | None = None,
                 tools: str | Path | Sequence[str | Path] | None = None) -> None:
        crop_box((0, 0, 1, 1), crop_margin, crop_aspect)  # refuses a bad margin or aspect
        self.checkpoint = load_checkpoint(checkpoint or DEMO_CHECKPOINT, device=device)
        self.heads = self.checkpoint.heads
        self.device = device
        self.autocast = native_bf16(device) if autocast is None else autocast
        self.image_size = self.checkpoint.image_size
        self.backbone = load_backbone(self.checkpoint.backbone, backbone_weights,
                                      key_block=self.checkpoint.key_block).to(device)
        self.backbone_id = backbone_id(self.checkpoint.backbone, backbone_weights, self.backbone)
        self.feature_cache = cache_dir() / "features"
        self.batch_size = batch_size
        self.crop_margin = crop_margin
        self.crop_aspect = crop_aspect
        self._features: OrderedDict[bytes, dict[str, torch.Tensor]] = OrderedDict()
        self._features_capacity = feature_cache
        self._embeddings: OrderedDict[bytes, np.ndarray] = OrderedDict()  # tool classifier's
        self._features_lock = threading.Lock()
        self.backbone_images = 0  # images the backbone has run on (the LRU's misses)
        if choose_by not in CHOOSE_BY:
            raise InputError(None, "--choose-by", " or ".join(CHOOSE_BY), choose_by)
        #: how a candidate is chosen with no object named but a tool: "tool" (ours: P(tool)
        #: of the checkpoint's tool classifier, <stem>.tools.json, × the task score),
        #: "tool-alone" (P(tool)) or "task" (the heads' task score on each crop alone)
        self.choose_by = choose_by
        if gesture_from not in GESTURE_FROM:
            raise InputError(None, "--gesture-from", " or ".join(GESTURE_FROM), gesture_from)
        self.gesture_from = gesture_from  # with no tool named (GESTURE_FROM)
        classifier = classifier_path(self.checkpoint.path) if self.checkpoint.path else None
        self.tool_classifier: ToolClassifier | None = (
            load_classifier(classifier) if classifier is not None and classifier.exists()
            else None)
        #: ours, a named option: where it holds the tool and task, the fine map is the
        #: memory's (:mod:`gaafdex_core.model.part_memory`) instead of the heads'
        self.part_memory: PartMemory | None = None
        self._part_tokens: OrderedDict[bytes, np.ndarray] = OrderedDict()
        if part_memory is not None:
            self.part_memory = self._memory(part_memory)
        own = memory_path(self.checkpoint.path) if self.checkpoint.path else None
        #: the second opinion on the part for the confidence (its ``maps_agree``): the part
        #: memory, else the checkpoint's own ``<stem>.parts.safetensors`` (the map stays the
        #: heads')
        self.opinion: PartMemory | None = self.part_memory or (
            self._memory(own) if own is not None and own.is_file() else None)
        #: the confidence's calibration: the checkpoint's ``<stem>.confidence.json``, else the
        #: demo checkpoint's (its ``calibration`` names which), else none (parts only)
        self.calibration = find_calibration(self.checkpoint.path)
        #: known tools (``--tools DIR``, :mod:`gaafdex_core.known_tools`): fitted to the
        #: candidates; a trusted fit chooses the object and draws the part (issue 34)
        self.known_tools: list[KnownTool] = load_tool_library(tools) if tools else []
        if self.heads.config.dim != self.backbone.dim:
            raise InputError(self.checkpoint.path, "heads.dim",
                             f"the backbone's width {self.backbone.dim}", self.heads.config.dim)

    @property
    def name(self) -> str:
        """Model name and version, for people and correction records."""
        return f"GAAF-Dex {self.checkpoint.backbone} · {self.checkpoint.name}"

    def registrations(self, capture: RGBDCapture, targets: list[Target], tool: str | None,
                      task: str, plane: SupportPlane | None = None
                      ) -> list[Registration | None]:
        """Per target, the best trusted fit of a known tool (the named one, else any that
        goes with the task) to its mask's points (not sunk into ``plane``), or None."""
        from gaafdex_core.registration import register_tool

        known = [k for k in self.known_tools if (k.tool == tool if tool else task in k.regions)]
        out: list[Registration | None] = []
        for t in targets:
            fits = [r for k in known if t.mask is not None
                    and (r := register_tool(capture, t.mask, k, plane=plane)) is not None
                    and r.trusted]
            out.append(max(fits, key=lambda r: r.fitness, default=None))
        return out

    def _memory(self, path: str | Path) -> PartMemory:
        """A part memory of this checkpoint's backbone (an :class:`InputError` otherwise)."""
        memory = load_part_memory(path)
        if memory.backbone != self.checkpoint.backbone:
            raise InputError(path, "backbone", f"a memory of the checkpoint's backbone "
                             f"{self.checkpoint.backbone}", memory.backbone)
        return memory

    def memory_map(self, capture: RGBDCapture, target: Target, tool: str | None, task: str,
                   memory: PartMemory | None = None) -> np.ndarray | None:
        """The part memory's (or ``memory``'s) fine map of a target at the capture's size
        (pasted back and masked to the object, as :meth:`target_maps`), or None where the
        memory does not hold the tool and task (or there is no memory)."""
        memory = memory if memory is not None else self.part_memory
        if memory is None or not memory.has(tool, task):
            return None
        assert tool is not None
        image = self.target_images(capture, [target])[0]
        tokens = self._cached(self._part_tokens, [image], lambda todo: list(crop_tokens(
            self.backbone, todo, block=memory.block, image_size=memory.image_size,
            device=self.device, batch=self.batch_size)))[0]
        heat = memory.crop_map(tokens, tool, task, image.shape[:2])
        if target.box is None:
            return heat
        heat = paste_map(heat, self.crop(target), (capture.height, capture.width))
        return heat if target.mask is None else masked_heat(heat, target.mask)

    @property
    def version(self) -> str:
        """The checkpoint's name and weights hash (what records store)."""
        return self.checkpoint.version

    def maps(self, rgb: np.ndarray, task: str) -> dict[str, np.ndarray]:
        """Fine and coarse heatmaps (H×W in [0, 1], the image's size), gesture scores and the
        task score."""
        return image_maps(self.backbone, self.heads, rgb, task, image_size=self.image_size,
                          device=self.device, autocast=self.autocast)

    @staticmethod
    def _digests(images: list[np.ndarray]) -> list[bytes]:
        """Each image's key in the LRUs (its pixels and shape)."""
        return [hashlib.blake2b(np.ascontiguousarray(im).tobytes(), digest_size=16,
                                person=str(im.shape).encode()[:16]).digest() for im in images]

    def _cached(self, lru: OrderedDict[bytes, Any], images: list[np.ndarray],
                compute: Callable[[list[np.ndarray]], list[Any]]) -> list[Any]:
        """Each image's value from ``lru`` (keyed by its pixels), the missing ones computed
        at once by ``compute``; the least recently used beyond the capacity dropped."""
        digests = self._digests(images)
        with self._features_lock:
            missing = list(dict.fromkeys(d for d in digests if d not in lru))
            if missing:
                computed = compute([images[digests.index(d)] for d in missing])
                lru.update(zip(missing, computed, strict=True))
            found = [lru[d] for d in digests]
            for d in digests:
                lru.move_to_end(d)
            while len(lru) > max(self._features_capacity, len(set(digests))):
                lru.popitem(last=False)
        return found

    def features(self, images: list[np.ndarray]) -> dict[str, torch.Tensor]:
        """What every task's heads read of RGB images (the heads' task-free outputs over the
        backbone's keys, stacked): from the LRU where it has them, the others through the
        backbone in batches of ``batch_size``."""
        def compute(todo: list[np.ndarray]) -> list[dict[str, torch.Tensor]]:
            out = []
            for s in range(0, len(todo), self.batch_size):
                chunk = todo[s:s + self.batch_size]
                keys = images_keys(self.backbone, chunk, image_size=self.image_size,
                                   device=self.device, autocast=self.autocast,
                                   batch=self.batch_size)
                with torch.no_grad():
                    shared = self.heads.ego_shared(keys.to(self.device))
                self.backbone_images += len(chunk)
                out += [{k: v[n] for k, v in shared.items()} for n in range(len(chunk))]
            return out
        found = self._cached(self._features, images, compute)
        return {k: torch.stack([f[k] for f in found]) for k in found[0]} if found else {}

    def embeddings(self, images: list[np.ndarray]) -> np.ndarray:
        """The tool classifier's features of images (:func:`crop_embeddings`), kept in an LRU
        like :meth:`features` (a scene's candidates are embedded once, whatever the task or
        tool asked next)."""
        size = self.tool_classifier.image_size if self.tool_classifier else IMAGE_SIZE
        found = self._cached(self._embeddings, images, lambda todo: list(crop_embeddings(
            self.backbone, todo, image_size=size, device=self.device, batch=self.batch_size)))
        return np.stack(found) if found else np.zeros((0, 2 * self.backbone.dim), np.float32)

    def clear_features(self) -> None:
        """Forget every image's features (the next call runs the backbone again)."""
        with self._features_lock:
            self._features.clear()
            self._embeddings.clear()
            self._part_tokens.clear()

    def target_images(self, capture: RGBDCapture, targets: list[Target]) -> list[np.ndarray]:
        """What the model sees of each target: the whole image, or the object's crop."""
        return [capture.color if t.box is None else crop_image(capture.color, self.crop(t))
                for t in targets]

    def tool_images(self, capture: RGBDCapture, targets: list[Target],
                    context: str | None = None) -> list[np.ndarray]:
        """What the tool classifier sees of each target: :meth:`target_images`, in the
        ``box`` context (default: the classifier's own) with everything outside the target's
        box filled (:func:`~gaafdex_core.model.tool_id.box_only`)."""
        if context is None:
            context = self.tool_classifier.context if self.tool_classifier else CONTEXTS[0]
        if context == "crop":
            return self.target_images(capture, targets)
        return [capture.color if t.box is None
                else crop_image(box_only(capture.color, t.box), self.crop(t)) for t in targets]

    def crop(self, target: Target) -> tuple[int, int, int, int]:
        """The crop the model sees of a target with a box (:func:`crop_box`)."""
        assert target.box is not None
        return crop_box(target.box, self.crop_margin, self.crop_aspect)

    def target_maps(self, capture: RGBDCapture, task: str, targets: list[Target]
                    ) -> list[dict[str, np.ndarray]]:
        """:meth:`maps` of each target, at the capture's size: an object's maps come from its
        crop, pasted back and masked to it."""
        crops = [None if t.box is None else self.crop(t) for t in targets]
        images = self.target_images(capture, targets)
        out = task_maps(self.heads, self.features(images), task, [im.shape[:2] for im in images])
        shape = (capture.height, capture.width)
        for m, t, c in zip(out, targets, crops, strict=True):
            if c is None or t.mask is None:
                continue
            for key in ("fine", "coarse"):
                pasted = paste_map(m[key], c, shape)
                if key == "fine":  # how much of it the object holds (the confidence's)
                    m["on_object"] = np.array((pasted * t.mask).sum() / max(pasted.sum(), 1e-12))
                m[key] = masked_heat(pasted, t.mask)
        return out

    @property
    def classifies_tools(self) -> bool:
        """Whether a named tool's candidate is chosen with the tool classifier."""
        return self.choose_by != "task" and self.tool_classifier is not None

    def choice_scores(self, task_scores: Sequence[float], p_tool: np.ndarray | None
                      ) -> np.ndarray:
        """What chooses among the candidates (the highest), by :attr:`choose_by`: P(tool)
        (``p_tool``, the named tool's probability per candidate; None: no tool named or no
        classifier) × the task score, P(tool) alone, or the task score."""
        scores = np.asarray(task_scores, dtype=float)
        if p_tool is None or not self.classifies_tools:
            return scores
        return np.asarray(p_tool, dtype=float) * (scores if self.choose_by == "tool" else 1.0)

    def predict(self, capture: RGBDCapture, task: str, *, hand: InspireHand | None = None,
                target: Target | None = None, objects: SceneObjects | None = None,
                tool: str | None = None, use_tools: bool = True
                ) -> tuple[GraspProposal, dict[str, Any]]:
        """The grasp proposal for a capture and task, and the maps it came from.

        ``target``: the object (or box) to work on; else, with ``objects``, the candidate
        with the best task score (each candidate's score in the proposal's ``candidates``); else
        the whole image. ``tool`` fixes the gesture through FAH's task–tool table (an
        :class:`InputError` when the pair is not one of them); without one, the heads' most
        likely gesture, or with ``gesture_from="tool"`` the one of the tool classifier's
        likeliest tool of the task (and the proposal names the capture's own tool, if any).
        ``use_tools`` false: the known tools are not fitted (the model's map and choice).
        """
        check_task(task)
        gid: int | None = None
        if tool is not None:
            check_tool(tool, field="tool")
            gid = gesture_for(task, tool)
            if gid is None:
                raise InputError(None, "tool", f"a tool that goes with {task} (FAH's task–tool "
                                 "pairs)", tool)
        candidates: list[dict[str, Any]] = []
        if target is None and objects is not None and objects.objects:
            targets = [Target.of(o) for o in objects.objects]
            all_maps = self.target_maps(capture, task, targets)
            scores = [float(m["task_score"]) for m in all_maps]
            candidates = [{"id": t.object_id, "box": list(t.box or ()), "score": s}
                          for t, s in zip(targets, scores, strict=True)]
            best = int(np.argmax(scores))
            choice = list(scores)  # what chose the object (the confidence's margin)
            fits = (self.registrations(capture, targets, tool, task, objects.plane)
                    if self.known_tools and use_tools else [])
            for c, f in zip(candidates, fits, strict=False):
                c["registration"] = None if f is None else f.to_json()
            if self.classifies_tools:
                assert self.tool_classifier is not None
                emb = self.embeddings(self.tool_images(capture, targets))
                classifier = self.tool_classifier
                for c, e in zip(candidates, emb, strict=True):
                    c["tools"] = classifier.top(e)
                if tool is not None:
                    p_tool = classifier.tool_scores(emb, tool)
                    for c, p in zip(candidates, p_tool, strict=True):
                        c["tool_score"] = float(p)
                    choice = list(self.choice_scores(scores, p_tool))
                    best = int(np.argmax(choice))
            if any(f is not None for f in fits):  # a trusted fit names the object
                best = max((j for j, f in enumerate(fits) if f is not None),
                           key=lambda j: fits[j].fitness)  # type: ignore[union-attr]
            target, m = targets[best], all_maps[best]
            registered = fits[best] if fits else None
        else:
            choice, best = [], 0
            target = target or Target()
            m = self.target_maps(capture, task, [target])[0]
            registered = (self.registrations(capture, [target], tool, task)[0]
                          if self.known_tools and use_tools else None)
        model, gesture_source = self.name, f"tool: {tool}"
        if gid is None and self.gesture_from == "tool" and self.tool_classifier is not None:
            found = self.tool_classifier.task_gesture(
                self.embeddings(self.tool_images(capture, [target]))[0], task)
            if found is not None:
                gid, gesture_source = found[0], f"tool classifier: {found[1]} ({found[2]:.2f})"
                model += f" + gesture of the tool classifier's {found[1]} ({found[2]:.2f})"
        if gid is None:
            gid, gesture_source = int(np.argmax(m["gesture_scores"])), "heads"
        remembered = self.memory_map(capture, target, tool or capture.tool, task)
        if registered is not None:
            from gaafdex_core.registration import region_heatmap

            known = next(k for k in self.known_tools if k.name == registered.tool)
            heat = region_heatmap(capture, known, task, registered.T_camera_tool)
            if heat.any():
                remembered = heat if target.mask is None else masked_heat(heat, target.mask)
                model += f" + registered {known.name} (fitness {registered.fitness:.2f})"
                tool = tool or known.tool
            else:
                registered = None  # the part is out of sight: the model's map
        if remembered is not None and registered is None:
            assert self.part_memory is not None
            model += f" + part memory ({self.part_memory.exemplars} exemplars)"
        other = None  # the second opinion on the part (the confidence's maps_agree)
        if remembered is not None:
            m = dict(m, fine=remembered, heads_fine=m["fine"])
            other = m["heads_fine"] if registered is None else None
        elif self.opinion is not None:
            classed = candidates[best].get("tools") or {} if candidates else {}
            guess = tool or capture.tool or next((k for k in classed if k != "none"), None)
            other = self.memory_map(capture, target, guess, task, self.opinion)
        proposal = propose_grasp(replace(capture, tool=tool or capture.tool), m["fine"], task,
                                 gesture_id=gid, hand=hand, contact_mask=target.mask,
                                 gesture_scores=[float(x) for x in m["gesture_scores"]],
                                 model=model, source=capture.source,
                                 gesture_source=gesture_source)
        proposal.object = target.to_json()
        if proposal.object is not None:
            proposal.object["score"] = float(m["task_score"])
            if registered is not None:
                proposal.object["registration"] = registered.to_json()
        proposal.map_source = "registered" if registered is not None else "model"
        proposal.candidates = candidates or None
        proposal.confidence = self.confidence(capture, proposal, m, target, choice, best,
                                              gesture_given=tool is not None, hand=hand,
                                              registered=registered, other=other)
        return proposal, m

    def confidence(self, capture: RGBDCapture, proposal: GraspProposal, m: dict[str, Any],
                   target: Target, choice: Sequence[float], best: int, *,
                   gesture_given: bool, hand: InspireHand | None = None,
                   registered: Registration | None = None, other: np.ndarray | None = None
                   ) -> dict[str, Any]:
        """The proposal's ``confidence`` (:func:`~gaafdex_core.confidence.assess`): its parts,
        and the calibrated probability where the checkpoint (or the demo's) has a
        calibration."""
        from gaafdex_core.confidence import assess, proposal_parts

        parts = proposal_parts(capture, proposal, m["fine"], task_score=float(m["task_score"]),
                               mask=target.mask, box=target.box,
                               on_object=float(m["on_object"]) if "on_object" in m else None,
                               choice=choice, chosen=best, gesture_given=gesture_given,
                               hand=hand, fitness=None if registered is None
                               else registered.fitness, other=other)
        return assess(parts, self.calibration)
