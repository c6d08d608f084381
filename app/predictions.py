"""The model's proposals for the review app: what it needs of a model, and bounded caches,
shared by every tab, of each capture's object candidates and of proposals per capture × task
× object choice × tool, which wait for a model still loading.

An object choice is ``"auto"`` (every candidate scored for the task, the best chosen),
``"whole"`` (the whole image) or a candidate's id as text.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Protocol

import numpy as np

from gaafdex_core.capture import RGBDCapture
from gaafdex_core.errors import InputError
from gaafdex_core.hand import InspireHand
from gaafdex_core.objects import SceneObjects, Target, objects_or_none
from gaafdex_core.proposal import GraspProposal
from gaafdex_core.taxonomy import gesture_for

log = logging.getLogger(__name__)
DEFAULT_CACHED_PROPOSALS = 64
DEFAULT_CACHE_BYTES = 512 * 2**20  # the proposals' heatmaps held, at most
CACHED_OBJECT_SETS = 16
AUTO, WHOLE = "auto", "whole"


def default_tool(capture: RGBDCapture, task: str) -> str | None:
    """The tool a proposal starts with: the capture's, when it goes with the task (FAH's
    task–tool pairs), else unknown (None: the model's gesture)."""
    tool = capture.tool
    return tool if tool is not None and gesture_for(task, tool) is not None else None


class ProposalModel(Protocol):
    """What the session needs of a model (:class:`gaafdex_core.predict.Predictor` is one)."""

    @property
    def name(self) -> str: ...

    @property
    def version(self) -> str | None: ...

    def predict(self, capture: RGBDCapture, task: str, *, hand: InspireHand | None = None,
                target: Target | None = None, objects: SceneObjects | None = None,
                tool: str | None = None, use_tools: bool = True
                ) -> tuple[GraspProposal, dict[str, np.ndarray]]: ...


class PredictionCache:
    """Model proposals per (capture id, task), the ``capacity`` most recently used, shared by
    every session of a server. ``model`` is None when there is none (``unavailable`` says
    why)."""

    def __init__(self, model: ProposalModel | None, *, hand: InspireHand | None = None,
                 unavailable: str | None = None,
                 capacity: int = DEFAULT_CACHED_PROPOSALS, loaded: bool = True,
                 precomputed: Path | None = None, max_bytes: int = DEFAULT_CACHE_BYTES) -> None:
        self.model = model
        self.precomputed = precomputed  # gaafdex predict --tasks … --out DIR
        #: (capture id, task) → why its batch proposal was refused (the model proposed)
        self.refused: dict[tuple[str, str], str] = {}
        self.max_bytes = max_bytes
        self._bytes = 0
        self.hand = hand
        self.unavailable = unavailable
        self.capacity = capacity
        self._loaded = threading.Event()
        if loaded:
            self._loaded.set()
        self._cache: OrderedDict[tuple[str, str, str, str | None, bool],
                                 tuple[GraspProposal, np.ndarray]] = OrderedDict()
        self._cache_lock = threading.Lock()
        self._objects: OrderedDict[str, SceneObjects] = OrderedDict()
        self._objects_lock = threading.Lock()
        self._inference_lock = threading.Lock()
        #: (capture id, task) → the confidence of its default proposal (auto object), of
        #: every one made or read so far (kept beyond the cache: a float each)
        self._confidences: dict[tuple[str, str], float] = {}
        self._batch_scanned = precomputed is None

    def confidence(self, capture_id: str, task: str) -> float | None:
        """The calibrated confidence of a capture × task's default proposal, when it has
        been made or is in the batch folder (None: not yet known)."""
        if not self._batch_scanned:
            self.scan_batch_confidences()
        return self._confidences.get((capture_id, task))

    def scan_batch_confidences(self) -> int:
        """Read every batch proposal's confidence (``--proposals DIR``,
        :func:`~gaafdex_core.batch.batch_confidences`); returns how many were read."""
        from gaafdex_core.batch import batch_confidences

        self._batch_scanned = True
        if self.precomputed is None or not self.precomputed.is_dir():
            return 0
        found = batch_confidences(self.precomputed)
        for key, (prob, _) in found.items():
            self._confidences.setdefault(key, prob)
        return len(found)

    def _remember_confidence(self, proposal: GraspProposal, task: str) -> None:
        prob = (proposal.confidence or {}).get("probability")
        if prob is not None:
            self._confidences[(proposal.capture_id, task)] = float(prob)

    def set_model(self, model: ProposalModel | None, *, unavailable: str | None = None
                  ) -> None:
        """The model, once loaded (``loaded=False`` at construction: loading elsewhere), or
        None with the reason; whoever waits for it goes on."""
        self.model, self.unavailable = model, unavailable
        self._loaded.set()

    def wait_loaded(self, timeout: float | None = None) -> bool:
        """Wait until the model is loaded, or known to be unavailable."""
        return self._loaded.wait(timeout)

    @property
    def model_name(self) -> str:
        """The model's name for people."""
        return self.model.name if self.model is not None else "no model"

    @property
    def checkpoint_version(self) -> str | None:
        """The checkpoint's name and weights hash (None without a model)."""
        return self.model.version if self.model is not None else None

    def cached(self, capture_id: str, task: str, choice: str = AUTO, tool: str | None = None,
               *, use_tools: bool = True) -> bool:
        """Whether the proposal is in the cache."""
        return (capture_id, task, choice, tool, use_tools) in self._cache

    def objects(self, capture: RGBDCapture) -> SceneObjects:
        """The capture's object candidates (:func:`~gaafdex_core.objects.find_objects`,
        computed once while cached; none when its depth has no valid pixel)."""
        with self._objects_lock:
            hit = self._objects.get(capture.capture_id)
            if hit is not None:
                self._objects.move_to_end(capture.capture_id)
                return hit
            found = objects_or_none(capture)
            self._objects[capture.capture_id] = found
            while len(self._objects) > CACHED_OBJECT_SETS:
                self._objects.popitem(last=False)
            return found

    def __len__(self) -> int:
        return len(self._cache)

    def _lookup(self, key: tuple[str, str, str, str | None, bool]
                ) -> tuple[GraspProposal, np.ndarray] | None:
        with self._cache_lock:
            hit = self._cache.get(key)
            if hit is not None:
                self._cache.move_to_end(key)
            return hit

    def get(self, capture: RGBDCapture, task: str, choice: str = AUTO,
            tool: str | None = None, *, use_tools: bool = True
            ) -> tuple[GraspProposal, np.ndarray]:
        """The proposal and its fine heatmap for an object choice and a tool (computed once
        while cached; ``use_tools`` false: without fitting the known tools, the model's map);
        an unknown candidate id is an :class:`InputError`."""
        key = (capture.capture_id, task, choice, tool, use_tools)
        hit = self._lookup(key)  # a cached answer never waits for a running inference
        if hit is not None:
            return hit
        if (self.precomputed is not None and choice == AUTO and use_tools
                and tool == default_tool(capture, task)):
            found = self._precomputed(capture, task)
            if found is not None:
                self._store(key, found)
                self._remember_confidence(found[0], task)
                return found
        self.wait_loaded()
        with self._inference_lock:  # one inference at a time (the prefetch, other tabs)
            hit = self._lookup(key)
            if hit is not None:
                return hit
            if self.model is None:
                raise InputError(None, "--checkpoint", "a model checkpoint",
                                 self.unavailable or "none loaded")
            target, objects = None, None
            if choice == WHOLE:
                target = Target()
            elif choice == AUTO:
                objects = self.objects(capture)
            else:
                try:
                    oid = int(choice)
                except ValueError:
                    raise InputError(None, "object", "auto, whole or a candidate id",
                                     choice) from None
                target = Target.of(self.objects(capture).get(oid))
            proposal, maps = self.model.predict(capture, task, hand=self.hand, target=target,
                                                objects=objects, tool=tool,
                                                use_tools=use_tools)
            why = self.refused.get((capture.capture_id, task)) if choice == AUTO else None
            proposal.source = "model" if why is None else \
                f"model (the batch's proposal was refused: {why})"
            self._store(key, (proposal, maps["fine"]))
            if choice == AUTO:
                self._remember_confidence(proposal, task)
            return proposal, maps["fine"]

    def _store(self, key: tuple[str, str, str, str | None, bool],
               value: tuple[GraspProposal, np.ndarray]) -> None:
        """Keep a proposal, dropping the least recently used beyond the count and bytes."""
        with self._cache_lock:
            old = self._cache.pop(key, None)
            if old is not None:
                self._bytes -= old[1].nbytes
            self._cache[key] = value
            self._bytes += value[1].nbytes
            while len(self._cache) > 1 and (len(self._cache) > self.capacity
                                            or self._bytes > self.max_bytes):
                self._bytes -= self._cache.popitem(last=False)[1][1].nbytes

    @property
    def cached_bytes(self) -> int:
        """The bytes of the heatmaps held."""
        return self._bytes

    def _precomputed(self, capture: RGBDCapture, task: str
                     ) -> tuple[GraspProposal, np.ndarray] | None:
        """The batch's proposal for a capture × task (None when it has none, or one made on
        another capture or size: the model then proposes)."""
        from gaafdex_core.batch import read_item

        assert self.precomputed is not None
        try:
            found = read_item(self.precomputed, capture.capture_id, task,
                              (capture.width, capture.height))
            if found is None:
                return None
            proposal, heat = found
            if proposal.capture_id != capture.capture_id:
                raise InputError(self.precomputed, "capture_id", capture.capture_id,
                                 proposal.capture_id)
        except InputError as err:  # the model proposes instead, and the operator is told
            self.refused[(capture.capture_id, task)] = str(err)
            log.warning("batch proposal refused, the model proposes: %s", err)
            return None
        proposal.source = f"batch {self.precomputed}"
        return proposal, heat
